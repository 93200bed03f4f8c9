"""The distributed sbatch script's preemption logic, run by bash with stand-ins for srun, scancel
and scontrol and a real ``torchrun`` (2 workers): USR2 to the batch shell reaches every worker while
the launcher survives it, the workers checkpoint and exit 0, and the job asks for a requeue; the
rerun resumes and exits 0 without one; a failing worker fails the job without a requeue."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from jdof_pipe.scheduler.sbatch import render_script
from tests.slurm_fakes import SCONTROL, SRUN, WORKER, distributed_spec, free_port, write_exe

SCANCEL = """#!/bin/bash
echo "scancel $*" >> '{d}/calls.log'
# like slurmstepd: signal every process of the step (launcher and workers)
kill -USR2 $(cat '{d}/step.pid' '{d}'/out/pid-*) 2>/dev/null || true
"""
def _wait_for(paths: list[Path], proc: subprocess.Popen, timeout: float = 60) -> None:
    deadline = time.time() + timeout
    while not all(p.exists() for p in paths):
        assert proc.poll() is None, f"the job exited ({proc.returncode}): {proc.communicate()[0]}"
        assert time.time() < deadline, f"timed out waiting for {paths}"
        time.sleep(0.05)


def _kill_leftovers(proc: subprocess.Popen, d: Path) -> None:
    """On a failure: the job's process group, and the launcher and workers by their recorded pids."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    for f in [d / "step.pid", *(d / "out").glob("pid-*")]:
        try:
            os.kill(int(f.read_text()), signal.SIGKILL)
        except (ValueError, ProcessLookupError, FileNotFoundError):
            pass


@pytest.fixture()
def job(tmp_path: Path) -> tuple[Path, dict[str, str]]:
    d = tmp_path
    bin_dir = d / "bin"
    bin_dir.mkdir()
    for name, text in (("srun", SRUN), ("scancel", SCANCEL), ("scontrol", SCONTROL)):
        write_exe(bin_dir / name, text.replace("{d}", str(d)))
    (d / "out").mkdir()
    worker = d / "worker.py"
    worker.write_text(WORKER)
    script = d / "job.sbatch"
    script.write_text(render_script(distributed_spec(d, worker, nproc=2, port=free_port())))
    env = dict(os.environ, PATH=f"{bin_dir}{os.pathsep}{os.environ['PATH']}", JDOF_TEST_OUT=str(d / "out"),
               SLURM_JOB_ID="55", SLURM_JOB_NODELIST="localhost", SLURM_NNODES="1", OMP_NUM_THREADS="1")
    return script, env


def test_usr2_checkpoints_requeues_and_rerun_resumes(job: tuple[Path, dict[str, str]]) -> None:
    script, env = job
    d = script.parent
    proc = subprocess.Popen(["bash", str(script)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    try:
        _wait_for([d / "out" / "started-0", d / "out" / "started-1"], proc)
        assert (d / "out" / "started-0").read_text().startswith("run train -m ")
        os.kill(proc.pid, signal.SIGUSR2)  # what --signal=B:USR2@S does S seconds before the time limit
        out, _ = proc.communicate(timeout=60)
    finally:
        _kill_leftovers(proc, d)
    assert proc.returncode == 0, out
    assert "workers exited (0) after USR2" in out  # torchrun outlived the signal and reported success
    assert (d / "out" / "ckpt-0").read_text() == "2" and (d / "out" / "ckpt-1").read_text() == "2"
    assert (d / "calls.log").read_text().splitlines() == ["scancel --signal=USR2 55", "scontrol requeue 55"]

    rerun = subprocess.run(["bash", str(script)], env=env, capture_output=True, text=True, timeout=60)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    assert (d / "out" / "resumed-0").read_text() == "2" and (d / "out" / "resumed-1").read_text() == "2"
    assert len((d / "calls.log").read_text().splitlines()) == 2  # no requeue without the signal


def test_failing_worker_fails_the_job_without_requeue(job: tuple[Path, dict[str, str]]) -> None:
    script, env = job
    res = subprocess.run(["bash", str(script)], env=dict(env, JDOF_TEST_FAIL="1"), capture_output=True, text=True,
                         timeout=60)
    assert res.returncode != 0
    assert not (script.parent / "calls.log").exists()
