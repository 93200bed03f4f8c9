"""Run stages: skip complete entries, build only missing parts, shard across processes or tasks.

``run(manifest, registry, targets)`` walks the resolved DAG in topological order. For each stage
whose entry is not complete it computes (or reads back) the part list, builds the parts this
process owns (``index % num_shards == shard_index``) in a process pool (forkserver) with a tqdm bar,
then, once every part exists, runs ``finalize`` and marks the entry complete. Each part is built
under a per-part flock, so concurrent runs never build the same part twice at once.
"""

from __future__ import annotations

import errno
import multiprocessing as mp
import os
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from tqdm import tqdm

from jdof_pipe.cache.entry import FINAL, Entry
from jdof_pipe.cache.reads import check_reads
from jdof_pipe.cache.store import quarantine_entry, remove_entry
from jdof_pipe.errors import Interrupted, StageFailed, UserError
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import Node, resolve
from jdof_pipe.stage import Context

Echo = Callable[[str], None]
DISK_FULL = (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)  # no space, file-size limit, quota


@dataclass
class StageReport:
    stage: str
    key: str
    built: list[str] = field(default_factory=list)
    skipped: int = 0  # parts already complete
    not_mine: int = 0  # parts owned by other shards
    complete: bool = False


def make_context(node: Node, inputs: dict[str, Entry], manifest: Manifest) -> Context:
    """The stage's context. Only a ``seeded`` stage (its key holds the seed) sees the manifest seed;
    every other stage runs with seed 0, so its output cannot depend on a seed its key lacks."""
    seed = manifest.seed if node.stage.seeded else 0
    return Context(node.stage, node.params, manifest, inputs, node.entry, seed, manifest.deterministic)


def ddp_rank() -> tuple[int, int]:
    """``(rank, world_size)`` from torchrun's environment (``(0, 1)`` outside torchrun)."""
    return int(os.environ.get("RANK", "0")), int(os.environ.get("WORLD_SIZE", "1"))


def _build_part_follower(ctx: Context, part: str) -> str:
    """A non-zero DDP rank of a distributed stage: run the part's code, commit nothing."""
    import tempfile

    from jdof_pipe.stage import PartWriter

    if ctx.entry.marker(part) is not None:
        return "done"
    with tempfile.TemporaryDirectory(prefix=f"jdof-rank{ddp_rank()[0]}-") as tmp:
        ctx.stage.run_part(ctx, part, PartWriter(Path(tmp), part))
    return "built"


def build_part(ctx: Context, part: str, wait: bool = False) -> str:
    """Build one part under its lock: returns ``built``, ``done`` (already there) or ``busy``."""
    if ctx.stage.distributed and part != FINAL and ddp_rank()[0] != 0:
        return _build_part_follower(ctx, part)
    entry = ctx.entry
    lock = entry.lock(part)
    lock.blocking = wait
    with lock:
        if not lock.acquired:
            return "busy"
        if entry.marker(part) is not None:
            return "done"
        read = check_reads(ctx.stage.name, part, ctx.inputs)  # nothing is built on damaged bytes
        writer = entry.start_part(part)
        t0 = time.perf_counter()
        try:
            if part == FINAL:
                assert ctx.stage.finalize is not None
                ctx.stage.finalize(ctx, writer)
            else:
                ctx.stage.run_part(ctx, part, writer)
            entry.commit_part(writer, time.perf_counter() - t0, read)
        except BaseException as exc:
            shutil.rmtree(writer.staging, ignore_errors=True)
            if isinstance(exc, OSError) and exc.errno in DISK_FULL:
                what = exc.filename or f"its files in {entry.path}"
                raise UserError(f"stage {ctx.stage.name} part {part}: {os.strerror(exc.errno)} while writing {what}; "
                                "the part was discarded (free space or raise the limit, then rerun)") from None
            raise
    return "built"


def _pool_job(stage_name: str, ctx_fields: tuple, part: str) -> tuple[str, str]:
    """Process-pool entry point: re-load the stage from the registry (stages are not pickled)."""
    from jdof_pipe.determinism import configure

    stage = Registry.from_entry_points().get(stage_name)
    ctx = Context(stage, *ctx_fields)
    configure(ctx.deterministic, ctx.seed)
    return part, build_part(ctx, part)


def _ctx_fields(ctx: Context) -> tuple:
    return (ctx.params, ctx.manifest, ctx.inputs, ctx.entry, ctx.seed, ctx.deterministic, ctx.extra)


_TRACKER_QUIET = "ignore:resource_tracker:UserWarning"


def _stop_pool_workers(pool: ProcessPoolExecutor) -> None:
    """On an interrupt, end the pool's workers now instead of waiting for their parts (a killed part
    leaves only its temp folder, which the next run discards)."""
    for child in mp.active_children():
        child.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


def _build_parts(ctx: Context, parts: list[str], workers: int, pooled: bool) -> dict[str, str]:
    results: dict[str, str] = {}
    bar = tqdm(total=len(parts), desc=ctx.stage.name, unit="part", disable=None, file=sys.stderr)
    try:
        if workers <= 1 or len(parts) <= 1 or not pooled:
            for part in parts:
                results[part] = build_part(ctx, part)
                bar.update(1)
        else:
            mp_ctx = mp.get_context("forkserver")
            # An interrupt ends the workers before the pool's queues are closed; multiprocessing's
            # resource tracker (started with this interpreter's -W options) then unlinks their
            # semaphores itself and would say so on stderr, below the one "interrupted" line.
            if _TRACKER_QUIET not in sys.warnoptions:
                sys.warnoptions.append(_TRACKER_QUIET)
            with ProcessPoolExecutor(max_workers=min(workers, len(parts)), mp_context=mp_ctx) as pool:
                futures = [pool.submit(_pool_job, ctx.stage.name, _ctx_fields(ctx), p) for p in parts]
                try:
                    for fut in as_completed(futures):
                        try:
                            part, status = fut.result()
                        except UserError:
                            for f in futures:
                                f.cancel()
                            raise
                        except Exception as exc:  # a bug in a stage: surface it with its stage and part
                            for f in futures:
                                f.cancel()
                            raise StageFailed(f"stage {ctx.stage.name} failed: {type(exc).__name__}: {exc}") from exc
                        results[part] = status
                        bar.update(1)
                except (KeyboardInterrupt, Interrupted):
                    _stop_pool_workers(pool)
                    raise
    finally:
        bar.close()
    # parts another process was building: wait for its lock, then build them if it died
    for part, status in list(results.items()):
        if status == "busy":
            results[part] = build_part(ctx, part, wait=True)
    return results


def run_node(node: Node, inputs: dict[str, Entry], manifest: Manifest, *, shard_index: int = 0,
             num_shards: int = 1, workers: int = 1, pooled: bool = True, dry_run: bool = False,
             echo: Echo = print) -> StageReport:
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
    ctx = make_context(node, inputs, manifest)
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
        entry.create({"params": node.params, "inputs": {r: {"stage": node.inputs[r], "key": k}
                      for r, k in node.input_keys.items()}, "extra": node.extra,
                      "code_version": node.stage.version, "jdof_pipe_version": _version(), "parts": parts,
                      "sharded": node.stage.sharded})
    from jdof_pipe.determinism import configure

    configure(ctx.deterministic, ctx.seed)
    entry.sweep_staging()
    results = _build_parts(ctx, todo, workers, pooled)
    report.built = [p for p, s in results.items() if s == "built"]
    if entry.done_parts() >= set(parts):
        if node.stage.finalize is not None:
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
    a regular file, a read-only mount, no permission, a full disk)."""
    try:
        root.mkdir(parents=True, exist_ok=True)
        probe = root / f".write-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UserError(f"{root}: cache root is not writable ({exc.strerror or exc})") from None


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
                           dry_run=dry_run, echo=echo)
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
            if rep.complete and node.stage.notes is not None:
                for line in node.stage.notes(node.entry):
                    echo(f"{name} {node.key}: {line}")
        if not rep.complete and not dry_run:
            break  # downstream stages need this one complete
        if dry_run and not rep.complete:
            for later in list(nodes)[list(nodes).index(name) + 1:]:
                echo(f"{later} {nodes[later].key}: would run after {name}")
            break
    return reports
