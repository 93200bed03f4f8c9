"""``jdof-pipe``: validate, plan and run manifest-driven stages; inspect the cache."""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from jdof_pipe.cli.estimate_text import estimate_row, estimate_text

from jdof_pipe import __version__
from jdof_pipe.cli.common import Group, cache_root_option, manifest_option, open_manifest


@click.group(cls=Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="jdof-pipe")
def cli() -> None:
    """jdof-pipe: self-supervised depth and optical flow towards dynamic objects, as cached stages.

    Every command is driven by a manifest (YAML). Stages write content-addressed cache entries
    (<cache>/<stage>/<key>/); a rerun with nothing changed is a no-op. Exit codes: 0 success,
    1 a stage failed, 2 bad usage or bad input, 75 training preempted (SIGUSR2; checkpoint saved,
    rerun to resume).
    """


@cli.command()
@click.argument("manifest_path", metavar="MANIFEST", type=click.Path(dir_okay=False, path_type=Path))
def validate(manifest_path: Path) -> None:
    """Check MANIFEST against the schema: unknown keys, types, missing paths (exit 2 on error)."""
    manifest, registry = open_manifest(manifest_path, None)
    from jdof_pipe.resolve import resolve

    nodes = resolve(manifest, registry)
    click.echo(f"{manifest.path}: ok ({len(nodes)} stages: {', '.join(nodes)})")


@cli.command()
@manifest_option
@cache_root_option
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
@click.option("--estimate", is_flag=True,
              help="Also project each stage's CPU-hours and wall time for the manifest's full size, from the "
                   "part timings earlier runs recorded (this manifest's entries, else the newest entry of the "
                   "stage in the cache, e.g. a small trial run).")
@click.option("--nodes", type=int, default=1, show_default=True, help="With --estimate: nodes available.")
@click.option("--cpus-per-node", type=int, default=None, help="With --estimate: CPUs per node (default: this machine's).")
def plan(manifest_path: Path, cache_root: str | None, as_json: bool, estimate: bool, nodes: int,
         cpus_per_node: int | None) -> None:
    """Print each stage of the DAG with its cache key and state (done / partial k of n / missing /
    stale / unreadable); with --estimate, its projected cost too."""
    from jdof_pipe.resolve import resolve
    from jdof_pipe.state import node_state

    manifest, registry = open_manifest(manifest_path, cache_root)
    dag = resolve(manifest, registry)
    costs = {}
    if estimate:
        import os

        from jdof_pipe.errors import UserError
        from jdof_pipe.scheduler.estimate import estimate_all

        cpus = cpus_per_node or os.cpu_count() or 1
        if nodes < 1 or cpus < 1:
            raise UserError(f"--nodes and --cpus-per-node must be at least 1, got {nodes} and {cpus}")
        costs = {e.stage: e for e in estimate_all(dag, manifest, nodes, cpus)}
    rows = []
    for name, node in dag.items():
        st = node_state(node, manifest.path)
        row = {"stage": name, "key": node.key, "state": st.state, "done_parts": st.done,
               "total_parts": st.total, "inputs": {r: dag[u].key for r, u in node.inputs.items()},
               "path": str(node.entry.path)}
        if name in costs:
            row["estimate"] = estimate_row(costs[name])
        rows.append(row)
        if not as_json:
            ins = ", ".join(f"{r}={dag[u].name}" for r, u in node.inputs.items()) or "-"
            click.echo(f"{name:<16} {node.key}  {str(st):<18} inputs: {ins}")
            if name in costs:
                click.echo(f"{'':<16} {estimate_text(costs[name])}")
    if as_json:
        click.echo(json.dumps({"manifest": str(manifest.path), "cache_root": str(manifest.cache_root),
                               "stages": rows}, indent=2))


@cli.command()
@click.argument("stage", metavar="STAGE|all")
@manifest_option
@cache_root_option
@click.option("--shard-index", type=int, default=None, help="Build only parts with index % N == I.")
@click.option("--num-shards", type=int, default=None, help="N for --shard-index (default: SLURM_ARRAY_TASK_COUNT).")
@click.option("--force", is_flag=True, help="Rebuild STAGE's entry from scratch (upstream entries are kept).")
@click.option("--dry-run", is_flag=True, help="Print what would be built; build nothing.")
@click.option("--workers", type=int, default=None, help="Local process-pool size (default: manifest, then CPU count).")
def run(stage: str, manifest_path: Path, cache_root: str | None, shard_index: int | None,
        num_shards: int | None, force: bool, dry_run: bool, workers: int | None) -> None:
    """Run STAGE (or all) of the manifest and whatever it needs upstream; complete entries are skipped.

    With --shard-index/--num-shards (or SLURM_ARRAY_TASK_ID/SLURM_ARRAY_TASK_COUNT) only this
    process's parts of STAGE are built; upstream stages must then be complete already.
    """
    from jdof_pipe.runner import run as run_stages, shard_from_env

    t0 = time.perf_counter()
    manifest, registry = open_manifest(manifest_path, cache_root)
    index, count = shard_from_env(shard_index, num_shards)
    targets = None if stage == "all" else [stage]
    if targets and stage not in registry.names():
        from jdof_pipe.errors import UserError

        raise UserError(f"unknown stage {stage!r} (known: {', '.join(registry.names())}, or 'all')")
    run_stages(manifest, registry, targets, shard_index=index, num_shards=count, force=force,
               dry_run=dry_run, workers=workers, echo=click.echo)
    click.echo(f"done in {time.perf_counter() - t0:.1f} s (cache: {manifest.cache_root})")


STAGES_HEADER = ("# Stage reference\n\nGenerated by `jdof-pipe stages --markdown > docs/STAGES.md` (tests/test_docs.py "
                 "fails when it is out of date): every registered stage, its inputs, outputs and parameters.\n")


@cli.command("stages")
@click.option("--markdown", is_flag=True, help="Print the parameter reference as Markdown tables.")
def stages_cmd(markdown: bool) -> None:
    """List the registered stages with their inputs, parameters (defaults, types) and resources."""
    from jdof_pipe.registry import Registry

    registry = Registry.from_entry_points()
    if markdown:
        click.echo(STAGES_HEADER)
    for name in registry.names():
        st = registry.get(name)
        inputs = st.inputs if not callable(st.inputs) else "depends on params"
        if markdown:
            seeded = " The manifest seed is part of its key." if st.seeded else ""
            click.echo(f"### `{name}` (version {st.version})\n\n{st.doc}\n\nInputs: {inputs or '-'}. "
                       f"Outputs: {', '.join(st.outputs)}.{seeded}\n\n| param | default | type | meaning |\n|---|---|---|---|")
            for k, p in st.params.items():
                click.echo(f"| `{k}` | `{p.default!r}` | {p.describe()} | {p.doc} |")
            click.echo("")
        else:
            click.echo(f"{name} (v{st.version}{', seeded' if st.seeded else ''}): {st.doc}")
            for k, p in st.params.items():
                click.echo(f"    {k} = {p.default!r}  [{p.describe()}]  {p.doc}")


def _register_subcommands() -> None:
    from jdof_pipe.cli.ablation_cmd import ablation
    from jdof_pipe.cli.cache_cmd import cache
    from jdof_pipe.cli.export_cmd import export
    from jdof_pipe.cli.predict_cmd import predict
    from jdof_pipe.cli.results_cmd import results
    from jdof_pipe.cli.submit_cmd import status, submit

    cli.add_command(cache)
    cli.add_command(predict)
    cli.add_command(export)
    cli.add_command(submit)
    cli.add_command(status)
    cli.add_command(results)
    cli.add_command(ablation)


_register_subcommands()


def main() -> None:
    cli(prog_name="jdof-pipe")


if __name__ == "__main__":
    main()
