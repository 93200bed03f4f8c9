"""``submit``: walk the resolved DAG in order and give each unfinished stage one sbatch job.

* a complete entry is not submitted; a partial one submits only the tasks owning missing parts
  (:mod:`~jdof_pipe.scheduler.tasks`);
* a stage whose last submission is still queued or running is not submitted again: its job id is
  reused as the dependency of the stages after it (so running ``submit`` twice is harmless);
* each job waits for its inputs' jobs: ``sbatch --parsable --dependency=afterok:<id>[:<id>...]``
  (the script sets ``--kill-on-invalid-dep=yes``: a failed upstream cancels its dependants);
* the script lands in ``<entry>/slurm/submit-<n>.sbatch``, the job id in ``<entry>/slurm/jobs.json``.

``dry_run`` writes and submits nothing; it returns (and echoes) the scripts it would submit.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from jdof_pipe.errors import UserError
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import Node, resolve
from jdof_pipe.scheduler.jobs import load_jobs, record_job, write_script
from jdof_pipe.scheduler.sbatch import DEFAULT_SIGNAL_SECONDS, JobSpec, render_script
from jdof_pipe.scheduler.status import job_state
from jdof_pipe.scheduler.tasks import TaskPlan, plan_tasks

Echo = Callable[[str], None]


@dataclass
class Submission:
    """What happened to one stage: ``complete`` (skipped), ``queued`` (an earlier job is still
    active: ``job_id`` is that job), ``submitted`` or ``dry-run``."""

    stage: str
    key: str
    action: str
    job_id: str | None = None
    plan: TaskPlan | None = None
    script: Path | None = None
    text: str = ""
    dependency: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class SubmitOptions:
    """``python``: the interpreter jobs run (default ``sys.executable``, i.e. this venv);
    ``nodes``: node count of distributed stages (default ``resources.nodes`` if the manifest has it, else 1)."""

    sbatch: str = "sbatch"
    squeue: str = "squeue"
    scontrol: str = "scontrol"
    python: str | None = None
    workdir: Path | None = None
    nodes: int | None = None
    signal_seconds: int = DEFAULT_SIGNAL_SECONDS


def _active_job(node: Node, opts: SubmitOptions) -> str | None:
    jobs = load_jobs(node.entry)
    if not jobs:
        return None
    last = str(jobs[-1]["job_id"])
    return last if job_state(last, opts.squeue, opts.scontrol).active else None


def _sbatch(cmd: list[str], stage: str) -> str:
    if shutil.which(cmd[0]) is None:
        raise UserError(f"{cmd[0]} not found on PATH: is SLURM installed? (try scripts/slurm-local.sh start)")
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if res.returncode != 0:
        raise UserError(f"stage {stage}: {' '.join(cmd)} failed ({res.returncode}): {res.stderr.strip()}")
    match = re.match(r"^\s*(\d+)(;\S+)?\s*$", res.stdout)
    if not match:
        raise UserError(f"stage {stage}: sbatch --parsable printed {res.stdout.strip()!r}, not a job id")
    return match.group(1)


def job_spec(node: Node, plan: TaskPlan, manifest: Manifest, opts: SubmitOptions,
             estimated_time: str | None = None) -> JobSpec:
    """``estimated_time``: the task's ``--time`` when the manifest gives none (``plan --estimate``'s
    per-task wall time with a safety factor), else the stage's declared default."""
    nodes = opts.nodes or getattr(node.resources, "nodes", None) or 1
    resources = node.resources
    if estimated_time and not manifest.stage_resources.get(node.name, {}).get("time"):
        resources = dataclasses.replace(resources, time=estimated_time)
    return JobSpec(node.name, node.key, node.entry.path, manifest.path.resolve(),
                   manifest.cache_url or manifest.cache_root.resolve(),
                   resources, plan, opts.python or sys.executable, (opts.workdir or Path.cwd()).resolve(),
                   nodes=nodes, signal_seconds=opts.signal_seconds)


def estimated_times(nodes: dict[str, Node], manifest: Manifest) -> dict[str, str]:
    """``{stage: --time}`` from :mod:`.estimate` (2x the projected task wall time, at least 10 min)."""
    from jdof_pipe.scheduler.estimate import estimate_all, slurm_time

    return {e.stage: slurm_time(e.per_task_seconds) for e in estimate_all(nodes, manifest)
            if e.per_task_seconds is not None}


def submit(manifest: Manifest, registry: Registry, targets: list[str] | None = None, *, dry_run: bool = False,
           opts: SubmitOptions = SubmitOptions(), echo: Echo = print) -> list[Submission]:
    """Submit ``targets`` (default: the manifest's stages) and every unfinished stage they need."""
    nodes = resolve(manifest, registry, targets)
    times = estimated_times(nodes, manifest)
    jobs: dict[str, str] = {}  # stage -> job id (real, or a placeholder in a dry run)
    widths: dict[str, int] = {}
    out: list[Submission] = []
    for name, node in nodes.items():
        if node.entry.is_complete():
            n_parts = len(node.entry.parts())
            widths[name] = n_parts or 1
            out.append(Submission(name, node.key, "complete"))
            echo(f"{name} {node.key}: complete, not submitted")
            continue
        plan = plan_tasks(node, nodes, manifest, widths)
        widths[name] = plan.width
        active = _active_job(node, opts)
        if active is not None:
            jobs[name] = active
            out.append(Submission(name, node.key, "queued", active, plan))
            echo(f"{name} {node.key}: job {active} is still queued or running, not submitted again")
            continue
        deps = [jobs[up] for up in dict.fromkeys(node.inputs.values()) if up in jobs]
        text = render_script(job_spec(node, plan, manifest, opts, times.get(name)))
        dep_args = [f"--dependency=afterok:{':'.join(deps)}"] if deps else []
        if dry_run:
            jobs[name] = f"<job of {name}>"
            out.append(Submission(name, node.key, "dry-run", None, plan, None, text, deps))
            echo(f"# ==> {node.entry.path}/slurm/submit-<n>.sbatch, submitted with: "
                 + " ".join(["sbatch", "--parsable", *dep_args, "SCRIPT"]))
            echo(text)
            continue
        script = write_script(node.entry, text)
        job_id = _sbatch([opts.sbatch, "--parsable", *dep_args, str(script)], name)
        jobs[name] = job_id
        record_job(node.entry, {"job_id": job_id, "script": str(script), "kind": plan.kind,
                                "tasks": list(plan.tasks), "num_shards": plan.num_shards, "n_parts": plan.n_parts,
                                "missing": list(plan.missing), "dependency": deps,
                                "submitted": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "host": os.uname().nodename})
        out.append(Submission(name, node.key, "submitted", job_id, plan, script, text, deps))
        tasks = f"{len(plan.tasks)} array tasks" if plan.kind == "array" else plan.kind
        echo(f"{name} {node.key}: submitted job {job_id} ({tasks}"
             + (f", after {', '.join(deps)}" if deps else "") + f") -> {script}")
    return out
