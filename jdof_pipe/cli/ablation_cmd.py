"""``jdof-pipe ablation -m M [--quick] [--out docs/ABLATION.md]``: the paper's Table 1 study."""

from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path

import click

from jdof_pipe.cli.common import cache_root_option, manifest_option, open_manifest


@click.command("ablation")
@manifest_option
@cache_root_option
@click.option("--quick", is_flag=True, help="The manifest's quick: budget (a CI smoke run of the same study).")
@click.option("--out", "out", type=click.Path(dir_okay=False, path_type=Path), default=Path("docs/ABLATION.md"),
              show_default=True, help="The generated Markdown record; ablation.json is written next to it.")
@click.option("--only", multiple=True, metavar="ID", help="Run only these variant ids (repeatable).")
@click.option("--dry-run", is_flag=True, help="Print the variants, their train keys and the time plan; run nothing.")
@click.option("--workers", type=int, default=None, help="Local process-pool size for sharded stages.")
@click.option("--threads", type=int, default=None,
              help="torch threads for training (default: the manifest's ablation.threads, else torch's own).")
def ablation(manifest_path: Path, cache_root: str | None, quick: bool, out: Path, only: tuple[str, ...],
             dry_run: bool, workers: int | None, threads: int | None) -> None:
    """Train and evaluate every variant of the manifest's ablation: section (M / S, with and without
    BiE, each T_R) with the same data, seeds and budget; write OUT, ablation.json and the study's
    HTML report. Entries already in the cache are reused, so a rerun only builds what changed."""
    from jdof_pipe.ablation import expand, run_study
    from jdof_pipe.ablation.keep import load_study
    from jdof_pipe.ablation.estimate import describe_plan, plan
    from jdof_pipe.ablation.publish import publish

    manifest, registry = open_manifest(manifest_path, cache_root)
    spec = load_study(manifest, registry)
    if dry_run:
        from jdof_pipe.resolve import resolve

        shared, runs = expand(manifest, spec, registry, quick, only)
        for r in runs:
            key = resolve(r.manifest, registry, ["train"])["train"].key
            px = f" ({r.row.min_area_px:.0f} px here)" if r.row.min_area_px is not None else ""
            click.echo(f"{r.name:<22} {r.variant.label:<14} T_R={r.row.min_area or '-'}{px}  train {key}")
        click.echo(describe_plan(plan(runs, shared, registry, spec.budget(quick).estimate),
                                 spec.budget(quick).budget_minutes))
        return
    t0 = time.perf_counter()
    results, runs = run_study(manifest, spec, registry, quick=quick, only=only, workers=workers, threads=threads,
                              echo=click.echo)
    command = "jdof-pipe " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["ablation"] \
        else f"jdof-pipe ablation -m {manifest_path}{' --quick' if quick else ''}"
    jpath, report, md = publish(results, runs, registry, out, command, workers)
    click.echo(f"wrote {md}, {jpath}; report: {report} ({time.perf_counter() - t0:.0f} s)")
