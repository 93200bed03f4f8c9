"""Render the sbatch script of one stage: a job array, a single task, or ``srun torchrun``.

Every script runs ``jdof-pipe`` from the submitting interpreter (``sys.executable``, so the same
venv) with the manifest and the cache root as absolute paths, in the submit-time working directory
(``--chdir``), and logs each task to ``<entry>/slurm/logs/`` (``%A_%a.out`` for arrays, ``%j.out``
otherwise; stderr goes to the same file). Dependencies are not in the script: ``submit`` passes
``--dependency=afterok:...`` on the ``sbatch`` command line.

Distributed stages (``Stage.distributed``, e.g. ``train``): one ``srun`` task per node starts
``torchrun --nnodes $SLURM_NNODES --nproc_per_node G --rdzv_backend c10d --rdzv_endpoint
<first node>:29500``; ``G`` is the stage's gpus, or its cpus on a CPU-only stage (``cpus`` is per
node here). Preemption: ``#SBATCH --signal=B:USR2@S`` warns the batch shell ``S`` seconds before
the time limit; its trap forwards USR2 to every process of the job steps (``scancel --signal``,
torchrun's workers included: the launcher itself ignores USR2), waits for the workers to checkpoint
and exit, then ``scontrol requeue``s the job (``--requeue``), which resumes from the checkpoint.
The job is also requeued when the signal reached only the steps (``scancel --signal=USR2 JOB``
without ``--batch``): a preempted trainer exits 75 and leaves ``<entry>/work/preempted``
(:mod:`jdof_pipe.train.preempt`; torchrun reports its workers' 75 as 1, hence the marker, which the
script removes before each attempt so a stale one never requeues a failing job).
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass, field
from pathlib import Path

from jdof_pipe.scheduler.tasks import TaskPlan, compress_ids
from jdof_pipe.stage import Resources
from jdof_pipe.train.preempt import EXIT_CODE as PREEMPTED_EXIT, MARKER as PREEMPTED_MARKER

DEFAULT_SIGNAL_SECONDS = 300
DEFAULT_RDZV_PORT = 29500


@dataclass(frozen=True)
class JobSpec:
    """Everything one stage's script needs. ``entry_point`` is what python (or torchrun) runs
    before ``run STAGE ...``; tests swap it for a stand-in worker."""

    stage: str
    key: str
    entry_dir: Path
    manifest: Path
    cache_root: Path | str  # a remote cache: its URL (each node works on its own mirror)
    resources: Resources
    plan: TaskPlan
    python: str
    workdir: Path
    nodes: int = 1
    signal_seconds: int = DEFAULT_SIGNAL_SECONDS
    rdzv_port: int = DEFAULT_RDZV_PORT
    entry_point: tuple[str, ...] = field(default=("-m", "jdof_pipe.cli.main"))

    @property
    def log_dir(self) -> Path:
        return self.entry_dir / "slurm" / "logs"


def array_option(plan: TaskPlan, max_concurrent: int | None) -> str:
    """``--array`` value: the task ids as ranges, with ``%max_concurrent`` when the manifest sets it."""
    ids = compress_ids(plan.tasks)
    return f"{ids}%{max_concurrent}" if max_concurrent else ids


def _q(value: object) -> str:
    return shlex.quote(str(value))


def _headers(spec: JobSpec) -> list[str]:
    r, plan = spec.resources, spec.plan
    lines = [f"--job-name=jdof-{spec.stage}"]
    if plan.kind == "array":
        lines += [f"--array={array_option(plan, r.max_concurrent)}", "--ntasks=1",
                  f"--output={spec.log_dir}/%A_%a.out"]
    elif plan.kind == "distributed":
        lines += [f"--nodes={spec.nodes}", "--ntasks-per-node=1", f"--output={spec.log_dir}/%j.out",
                  "--open-mode=append", f"--signal=B:USR2@{spec.signal_seconds}", "--requeue"]
    else:
        lines += ["--ntasks=1", f"--output={spec.log_dir}/%j.out"]
    lines += [f"--cpus-per-task={r.cpus}", f"--mem={r.mem}", f"--time={r.time}"]
    if r.gpus:
        lines.append(f"--gpus-per-node={r.gpus}" if plan.kind == "distributed" else f"--gpus={r.gpus}")
    if r.partition:
        lines.append(f"--partition={r.partition}")
    if r.account:
        lines.append(f"--account={r.account}")
    lines += [f"--chdir={spec.workdir}", "--export=ALL", "--kill-on-invalid-dep=yes"]
    return [f"#SBATCH {x}" for x in lines]


def _run_args(spec: JobSpec) -> str:
    args = [*spec.entry_point, "run", spec.stage, "-m", spec.manifest, "--cache-root", spec.cache_root]
    return " ".join(_q(a) for a in args)


def _array_body(spec: JobSpec) -> list[str]:
    return [f"exec {_q(spec.python)} {_run_args(spec)} \\",
            f'    --shard-index "$SLURM_ARRAY_TASK_ID" --num-shards {spec.plan.num_shards}'
            f" --workers {spec.resources.cpus}"]


def _single_body(spec: JobSpec) -> list[str]:
    return [f"exec {_q(spec.python)} {_run_args(spec)} --workers {spec.resources.cpus}"]


def _distributed_body(spec: JobSpec) -> list[str]:
    nproc = spec.resources.gpus or spec.resources.cpus
    marker = _q(spec.entry_dir / "work" / PREEMPTED_MARKER)
    return [
        'head=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)',
        "preempted=0",
        f"rm -f {marker}  # written by a trainer that checkpointed and exited on USR2",
        "on_usr2() {  # time limit near: make every rank checkpoint and exit, then requeue",
        '  preempted=1; echo "jdof-pipe: USR2 at $(date -Is): forwarding to the job steps"',
        '  scancel --signal=USR2 "$SLURM_JOB_ID" || true',
        "}",
        "trap on_usr2 USR2",
        "# torchrun (the launcher) ignores USR2; its workers inherit that unless they install a handler",
        "srun --kill-on-bad-exit=1 bash -c 'trap \"\" USR2; exec \"$@\"' torchrun-launch \\",
        f"  {_q(spec.python)} -m torch.distributed.run --nnodes \"$SLURM_NNODES\" --nproc_per_node {nproc} \\",
        f'  --rdzv_backend c10d --rdzv_endpoint "$head:{spec.rdzv_port}" --rdzv_id "$SLURM_JOB_ID" \\',
        f"  {_run_args(spec)} &",
        "pid=$!",
        "while :; do  # a trapped signal interrupts wait: wait again until srun has exited",
        '  rc=0; wait "$pid" || rc=$?',
        '  kill -0 "$pid" 2>/dev/null || break',
        "done",
        f'if [ "$preempted" = 1 ] || [ "$rc" = {PREEMPTED_EXIT} ] || [ -e {marker} ]; then',
        '  echo "jdof-pipe: workers exited ($rc) after USR2; requeueing job $SLURM_JOB_ID"',
        '  scontrol requeue "$SLURM_JOB_ID"',
        "  exit 0",
        "fi",
        'exit "$rc"',
    ]


def render_script(spec: JobSpec) -> str:
    """The whole sbatch script text for ``spec``."""
    plan = spec.plan
    if plan.kind == "array":
        what = (f"{len(plan.tasks)} array tasks of {plan.num_shards} shards; "
                + (f"{len(plan.missing)} of {plan.n_parts} parts missing" if plan.n_parts is not None
                   else "part list not known yet (inputs pending)"))
        body = _array_body(spec)
    elif plan.kind == "distributed":
        what = f"distributed: srun torchrun on {spec.nodes} node(s), requeue on USR2"
        body = _distributed_body(spec)
    else:
        what = "one task"
        body = _single_body(spec)
    lines = ["#!/bin/bash", f"# jdof-pipe stage {spec.stage}, key {spec.key}: {what}",
             f"# entry: {spec.entry_dir}", *_headers(spec), "set -euo pipefail", *body]
    return "\n".join(lines) + "\n"
