"""``jdof-pipe submit`` (stages as SLURM jobs) and ``jdof-pipe status`` (cache state + job state).

Wire into the CLI with ``cli.add_command(submit)`` and ``cli.add_command(status)``.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import click

from jdof_pipe.cli.common import cache_root_option, manifest_option, open_manifest
from jdof_pipe.scheduler.sbatch import DEFAULT_SIGNAL_SECONDS


@click.command("submit")
@click.argument("stages", nargs=-1, metavar="[STAGE...]")
@manifest_option
@cache_root_option
@click.option("--scheduler", type=click.Choice(["slurm"]), default="slurm", show_default=True,
              help="The batch system (only SLURM for now).")
@click.option("--dry-run", is_flag=True, help="Print the sbatch scripts; write and submit nothing.")
@click.option("--nodes", type=click.IntRange(min=1), default=None,
              help="Nodes for distributed stages such as train (default: resources.nodes, else 1).")
@click.option("--signal-seconds", type=click.IntRange(min=1), default=DEFAULT_SIGNAL_SECONDS, show_default=True,
              help="Distributed stages get USR2 this long before the time limit, checkpoint and requeue.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable summary (after the scripts in a dry run).")
def submit(stages: tuple[str, ...], manifest_path: Path, cache_root: str | None, scheduler: str, dry_run: bool,
           nodes: int | None, signal_seconds: int, as_json: bool) -> None:
    """Submit STAGE(s) (default: the manifest's stages) and the unfinished stages they need to SLURM.

    One sbatch script per stage, written to <entry>/slurm/submit-<n>.sbatch: sharded stages become
    job arrays with one task per missing part (complete stages are skipped, partial ones submit only
    their missing parts), chained with --dependency=afterok; per-task logs in <entry>/slurm/logs/.
    Resources (partition, account, cpus, gpus, mem, time, num_shards, max_concurrent) come from the
    manifest. Jobs run this Python (same venv) in the current directory.
    """
    from jdof_pipe.scheduler.submit import SubmitOptions, submit as submit_stages

    manifest, registry = open_manifest(manifest_path, cache_root)
    opts = SubmitOptions(nodes=nodes, signal_seconds=signal_seconds)
    echo = (lambda _: None) if as_json and not dry_run else click.echo
    subs = submit_stages(manifest, registry, list(stages) or None, dry_run=dry_run, opts=opts, echo=echo)
    if as_json:
        click.echo(json.dumps([{"stage": s.stage, "key": s.key, "action": s.action, "job_id": s.job_id,
                                "kind": s.plan.kind if s.plan else None,
                                "tasks": list(s.plan.tasks) if s.plan else [],
                                "num_shards": s.plan.num_shards if s.plan else None,
                                "script": str(s.script) if s.script else None, "dependency": s.dependency}
                               for s in subs], indent=2))


@click.command("status")
@manifest_option
@cache_root_option
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def status(manifest_path: Path, cache_root: str | None, as_json: bool) -> None:
    """Each stage's cache state (done / partial k of n / missing / stale) and, for stages submitted
    with `jdof-pipe submit`, the SLURM state of their last job's tasks (squeue, else scontrol)."""
    from jdof_pipe.resolve import resolve
    from jdof_pipe.scheduler.jobs import load_jobs, slurm_dir
    from jdof_pipe.scheduler.status import job_state
    from jdof_pipe.state import node_state

    manifest, registry = open_manifest(manifest_path, cache_root)
    have_squeue = shutil.which("squeue") is not None
    rows = []
    for name, node in resolve(manifest, registry).items():
        st = node_state(node, manifest.path)
        jobs = load_jobs(node.entry)
        row = {"stage": name, "key": node.key, "state": st.state, "done_parts": st.done, "total_parts": st.total,
               "submissions": len(jobs), "job_id": None, "tasks": {}, "job_state": None}
        text = f"{name:<16} {node.key}  {str(st):<18}"
        if jobs:
            job = job_state(str(jobs[-1]["job_id"]))
            row.update(job_id=job.job_id, tasks=job.tasks, job_state=job.summary() if have_squeue else None,
                       logs=str(slurm_dir(node.entry) / "logs"))
            text += f" job {job.job_id}: " + (job.summary() if have_squeue else "unknown (squeue not found)")
        rows.append(row)
        if not as_json:
            click.echo(text)
    if as_json:
        click.echo(json.dumps({"manifest": str(manifest.path), "cache_root": str(manifest.cache_root),
                               "stages": rows}, indent=2))
