"""Stand-ins for SLURM's commands (small shell scripts on PATH) and tiny stages for submit tests.

``fake_slurm(dir)`` writes ``sbatch`` (records its arguments, prints job ids 101, 102, ...; fails
with a message while ``dir/sbatch.fail`` exists), ``squeue`` (prints the lines of ``dir/squeue.txt``
for the asked job id) and ``scontrol`` (knows no job).
"""

from __future__ import annotations

import json
import stat
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from jdof_pipe.stage import Context, PartWriter, Resources, Stage
from tests.toy_stages import COUNT, TOTAL

if TYPE_CHECKING:
    from jdof_pipe.scheduler.sbatch import JobSpec

SBATCH = """#!/bin/sh
D='{d}'
if [ -e "$D/sbatch.fail" ]; then echo "sbatch: error: invalid partition specified: nope" >&2; exit 1; fi
n=$(cat "$D/counter" 2>/dev/null || echo 100); n=$((n + 1)); echo "$n" > "$D/counter"
echo "$n $*" >> "$D/sbatch.log"
echo "$n"
"""
SQUEUE = """#!/bin/sh
for a; do id=$a; done
grep "^$id[_|]" '{d}/squeue.txt' 2>/dev/null
exit 0
"""
SCONTROL = """#!/bin/sh
echo "slurm_load_jobs error: Invalid job id specified" >&2; exit 1
"""


def write_exe(path: Path, text: str) -> Path:
    path.write_text(text)
    path.chmod(path.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    return path


def fake_slurm(d: Path) -> Path:
    """The bin folder with the three fakes (put it first on PATH)."""
    b = d / "bin"
    b.mkdir(parents=True, exist_ok=True)
    for name, text in (("sbatch", SBATCH), ("squeue", SQUEUE), ("scontrol", SCONTROL)):
        write_exe(b / name, text.format(d=d))
    return b


def sbatch_calls(d: Path) -> list[list[str]]:
    """``[[job id, arg, ...], ...]`` in call order."""
    log = d / "sbatch.log"
    return [line.split() for line in log.read_text().splitlines()] if log.exists() else []


def _per_part(ctx: Context, part: str, w: PartWriter) -> None:
    value = json.loads(ctx.inputs["numbers"].file(f"numbers/{part}.json").read_text())["value"]
    w.path(f"doubled/{part}.txt").write_text(str(2 * value))


#: sharded; one part per ``count`` part, so its part list is unknown until ``count`` is complete
PER = Stage(name="per", version="1", doc="doubles each count part", params={}, outputs=["doubled/*.txt"],
            parts=lambda ctx: list(ctx.inputs["numbers"].parts()), run_part=_per_part, inputs={"numbers": "count"})
#: distributed (torchrun) like ``train``
DIST = Stage(name="dist", version="1", doc="a DDP stand-in", params={}, outputs=["model.txt"],
             parts=lambda ctx: ["model"], run_part=lambda ctx, part, w: None, inputs={"doubled": "per"},
             sharded=False, distributed=True, resources=Resources(cpus=8, gpus=4, time="02:00:00"))
STAGES = {"count": COUNT, "total": TOTAL, "per": PER, "dist": DIST}


#: A torchrun worker standing in for the trainer: waits for USR2, "checkpoints" (ckpt-<rank>) and
#: exits 0; a rerun finding its checkpoint "resumes" (resumed-<rank>) and exits 0. Files go to
#: ``$JDOF_TEST_OUT``; ``$JDOF_TEST_FAIL`` makes it exit 3 at once.
WORKER = """import os, pathlib, signal, sys, time
out = pathlib.Path(os.environ["JDOF_TEST_OUT"])
rank, world = os.environ["RANK"], os.environ["WORLD_SIZE"]
if os.environ.get("JDOF_TEST_FAIL"):
    sys.exit(3)
got = []
signal.signal(signal.SIGUSR2, lambda sig, frame: got.append(sig))
ckpt = out / f"ckpt-{rank}"
if ckpt.exists():
    (out / f"resumed-{rank}").write_text(world)
    sys.exit(0)
(out / f"pid-{rank}").write_text(f"{os.getpid()}\\n")
(out / f"started-{rank}").write_text(" ".join(sys.argv[1:]))
deadline = time.time() + 60
while not got and time.time() < deadline:
    time.sleep(0.05)
if not got:
    sys.exit(4)
time.sleep(0.5)  # "saving the checkpoint" outlives the signal
ckpt.write_text(world)
"""


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def distributed_spec(d: Path, worker: Path, nproc: int, port: int) -> "JobSpec":
    """A ``train``-like job whose torchrun runs ``worker`` instead of ``jdof_pipe.cli.main``."""
    from jdof_pipe.scheduler.sbatch import JobSpec
    from jdof_pipe.scheduler.tasks import TaskPlan

    return JobSpec("train", "testkey", d / "entry", d / "m.yaml", d / "cache",
                   Resources(cpus=nproc, mem="1G", time="00:10:00"), TaskPlan("distributed", 1, (), 1, ("model",)),
                   sys.executable, d, rdzv_port=port, entry_point=(str(worker),))


# stand-ins for srun and scontrol in the preemption tests (``{d}``: the test's folder)
SRUN = """#!/bin/bash
while [ "${1#--}" != "$1" ]; do shift; done   # srun's own options
echo $$ > '{d}/step.pid'                      # the step's process: bash -c, exec'd into torchrun
exec "$@"
"""
SCONTROL = """#!/bin/bash
if [ "$1 $2" = "show hostnames" ]; then echo localhost; exit 0; fi
echo "scontrol $*" >> '{d}/calls.log'
"""
