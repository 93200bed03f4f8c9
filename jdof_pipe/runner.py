"""Run stages: skip complete entries, build only missing parts, shard across processes or tasks.

``run(manifest, registry, targets)`` walks the resolved DAG in topological order. For each stage
whose entry is not complete it computes (or reads back) the part list, builds the parts this
process owns (``index % num_shards == shard_index``) in a process pool (forkserver) with a tqdm bar,
then, once every part exists, runs ``finalize`` and marks the entry complete. How one part is
built (its lock, its input check, the pool) is :mod:`jdof_pipe.build`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable


from jdof_pipe.build import DISK_FULL, build_parts, build_part
from jdof_pipe.cache.entry import FINAL, Entry
from jdof_pipe.cache.mirror import STREAMED, pull_entry, pull_inputs, pull_state
from jdof_pipe.cache.remote import remote_of
from jdof_pipe.cache.store import quarantine_entry, remove_entry
from jdof_pipe.errors import UserError
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import Node, resolve
from jdof_pipe.stage import Context

Echo = Callable[[str], None]


@dataclass
class StageReport:
    stage: str
    key: str
    built: list[str] = field(default_factory=list)
    skipped: int = 0  # parts already complete
    not_mine: int = 0  # parts owned by other shards
    complete: bool = False


def make_context(node: Node, inputs: dict[str, Entry], manifest: Manifest,
                 registry: Registry | None = None) -> Context:
    """The stage's context. Only a ``seeded`` stage (its key holds the seed) sees the manifest seed;
    every other stage runs with seed 0, so its output cannot depend on a seed its key lacks."""
    seed = manifest.seed if node.stage.seeded else 0
    return Context(node.stage, node.params, manifest, inputs, node.entry, seed, manifest.deterministic, registry)


def run_node(node: Node, inputs: dict[str, Entry], manifest: Manifest, *, shard_index: int = 0,
             num_shards: int = 1, workers: int = 1, pooled: bool = True, dry_run: bool = False,
             echo: Echo = print, registry: Registry | None = None) -> StageReport:
    """Bring one stage's entry as close to complete as this process's share allows."""
    report = StageReport(node.name, node.key)
    entry = node.entry
    if entry.is_complete():
        report.complete = True
        return report
    for role, up in inputs.items():
        if not up.is_complete():
            raise UserError(f"stage {node.name}: input {role!r} (stage {up.stage}, key {up.key}) is not "
                            f"complete; run `jdof-pipe run {up.stage}` first")
    ctx = make_context(node, inputs, manifest, registry)
    if not dry_run:
        pull_inputs(inputs.values(), echo)
    meta = entry.meta()
    parts = meta["parts"] if meta else node.stage.parts(ctx)
    done = entry.done_parts()
    mine = [p for i, p in enumerate(parts) if i % num_shards == shard_index]
    todo = [p for p in mine if p not in done]
    report.skipped = len(mine) - len(todo)
    report.not_mine = len(parts) - len(mine)
    if dry_run:
        echo(f"{node.name} {node.key}: would build {len(todo)} of {len(parts)} parts"
             + (f" ({', '.join(todo[:8])}{' ...' if len(todo) > 8 else ''})" if todo else ""))
        return report
    if meta is None:
        entry.create({"manifest": str(manifest.path), "params": node.params,
                      "inputs": {r: {"stage": node.inputs[r], "key": k}
                      for r, k in node.input_keys.items()}, "extra": node.extra,
                      "code_version": node.stage.version, "jdof_pipe_version": _version(), "parts": parts,
                      "sharded": node.stage.sharded})
    from jdof_pipe.determinism import configure

    configure(ctx.deterministic, ctx.seed)
    entry.sweep_staging()
    results = build_parts(ctx, todo, workers, pooled)
    report.built = [p for p, s in results.items() if s == "built"]
    pull_state(entry)  # a remote cache: the parts other machines committed meanwhile
    if entry.done_parts() >= set(parts):
        if node.stage.finalize is not None:
            pull_entry(entry, STREAMED)  # finalize reads every part's files (tars are streamed)
            build_part(ctx, FINAL, wait=True)
        entry.mark_complete()
        report.complete = True
    return report


def _version() -> str:
    from jdof_pipe import __version__

    return __version__


def shard_from_env(shard_index: int | None, num_shards: int | None) -> tuple[int, int]:
    """``--shard-index/--num-shards``, else ``SLURM_ARRAY_TASK_ID/COUNT`` (offset by ``..._MIN``), else 0/1."""
    if shard_index is None and num_shards is None and "SLURM_ARRAY_TASK_ID" in os.environ:
        task = int(os.environ["SLURM_ARRAY_TASK_ID"]) - int(os.environ.get("SLURM_ARRAY_TASK_MIN", "0"))
        return task, int(os.environ.get("SLURM_ARRAY_TASK_COUNT", "1"))
    if (shard_index is None) != (num_shards is None):
        raise UserError("--shard-index and --num-shards go together")
    if shard_index is None:
        return 0, 1
    if num_shards < 1 or not 0 <= shard_index < num_shards:
        raise UserError(f"--shard-index must be in [0, {num_shards}) and --num-shards >= 1")
    return shard_index, num_shards


def check_cache_root(root: Path) -> None:
    """Create ``root`` if needed and prove it writable; a UserError naming it otherwise (a path under
    a regular file, a read-only mount, no permission, a full disk). A remote cache's store too."""
    try:
        root.mkdir(parents=True, exist_ok=True)
        probe = root / f".write-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UserError(f"{root}: cache root is not writable ({exc.strerror or exc})") from None
    remote = remote_of(root)
    if remote is not None:
        remote.check_writable()


def run(manifest: Manifest, registry: Registry, targets: list[str] | None = None, *, shard_index: int = 0,
        num_shards: int = 1, force: bool = False, dry_run: bool = False, workers: int | None = None,
        echo: Echo = print) -> list[StageReport]:
    """Run ``targets`` (default: every stage of the manifest) and whatever they need upstream."""
    if workers is not None and workers < 1:
        raise UserError(f"--workers must be at least 1 (the local process-pool size), got {workers}")
    nodes = resolve(manifest, registry, targets)
    wanted = set(targets or manifest.stages)
    sharded = num_shards > 1
    if force and sharded:
        raise UserError("--force cannot be combined with --shard-index (other shards' work would be lost)")
    if not dry_run:
        check_cache_root(Path(manifest.cache_root))
    reports = []
    for name, node in nodes.items():
        pull_state(node.entry)  # a remote cache: the store's view of this entry
        if force and name in wanted and node.entry.path.exists() and not dry_run:
            remove_entry(node.entry)
        n_workers = workers or manifest.workers or os.cpu_count() or 1
        if sharded and name not in wanted and not node.entry.is_complete():
            raise UserError(f"stage {name} (needed by {', '.join(sorted(wanted))}) is not complete; "
                            "a sharded run does not build upstream stages")
        inputs = {role: nodes[up].entry for role, up in node.inputs.items()}
        if not dry_run and node.entry.meta_problem():
            try:
                dest = quarantine_entry(node.entry)
                echo(f"{name} {node.key}: its meta.json is unreadable; moved the entry to {dest} and rebuilding it")
            except FileNotFoundError:
                pass  # another process of a sharded run moved it first
        try:
            rep = run_node(node, inputs, manifest, shard_index=shard_index if name in wanted else 0,
                           num_shards=num_shards if name in wanted else 1, workers=n_workers,
                           dry_run=dry_run, echo=echo, registry=registry)
        except OSError as exc:  # meta.json or the completion step: parts name themselves in build_part
            if exc.errno not in DISK_FULL:
                raise
            raise UserError(f"stage {name}: {os.strerror(exc.errno)} while writing {exc.filename or 'its entry'}"
                            "; complete parts are kept (free space or raise the limit, then rerun)") from None
        reports.append(rep)
        if not dry_run and rep.complete and not rep.built and not rep.skipped:
            echo(f"{name} {node.key}: complete (nothing to do)")
        elif not dry_run:
            status = "complete" if rep.complete else "incomplete (other shards pending)"
            echo(f"{name} {node.key}: built {len(rep.built)}, already done {rep.skipped}"
                 + (f", other shards {rep.not_mine}" if rep.not_mine else "") + f" -> {status}")
        if not dry_run and rep.complete and node.stage.notes is not None:
            for line in node.stage.notes(node.entry):
                echo(f"{name} {node.key}: {line}")
        if not rep.complete and not dry_run:
            break  # downstream stages need this one complete
        if dry_run and not rep.complete:
            for later in list(nodes)[list(nodes).index(name) + 1:]:
                echo(f"{later} {nodes[later].key}: would run after {name}")
            break
    return reports
