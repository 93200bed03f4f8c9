"""Preemption of ``jdof-pipe run train`` (SIGUSR2, what SLURM's ``--signal`` sends): the run
checkpoints at the next step boundary, prints one line, exits 75 with the entry incomplete, and a
rerun ends with exactly the weights of an uninterrupted run; under a 2-process torchrun (gloo) a
signal to one worker stops both ranks at the same step; the sbatch script requeues on exit 75 or
the trainer's marker even when its own trap never fired, and never on a stale marker."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
import torch
import yaml

from jdof_pipe.cache.entry import Entry
from jdof_pipe.checkpoint import load_checkpoint
from jdof_pipe.manifest import load_manifest
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.scheduler.sbatch import render_script
from jdof_pipe.train.metrics_log import LOSS_TERMS, read_metrics
from jdof_pipe.train.preempt import EXIT_CODE, MARKER
from tests.slurm_fakes import distributed_spec, write_exe
from tests.slurm_fakes import SCONTROL, SRUN
from tests.helpers import REG, UPSTREAM_12 as UPSTREAM, cli_env, worker_pid
from tests.helpers import STAGE_NETS as TINY

# checkpoint_every 0: the only mid-epoch checkpoint a run can write is the preemption's. One process:
# 2 epochs of 6 steps, masks refreshed before epoch 1; torchrun (2 ranks x 6 samples): 1 epoch of 6 steps.
TRAIN = {"epochs": 2, "batch_size": 1, "max_steps_per_epoch": 6, "refresh_every": 1, "checkpoint_every": 0,
         "num_workers": 0, "device": "cpu", "models": TINY}
DDP = {**TRAIN, "epochs": 1, "max_steps_per_epoch": None}
TORCHRUN = (sys.executable, "-m", "torch.distributed.run", "--standalone", "--nnodes", "1", "--nproc_per_node", "2")
LINE = re.compile(r"^train: preempted \(SIGUSR2\) at epoch (\d+) step (\d+); checkpoint saved to (\S+); "
                  r"rerun to resume$", re.M)


def write_manifest(folder: Path, train: dict | None = None) -> Path:
    path = folder / "m.yaml"
    body = {"cache_root": "cache", "seed": 5, "deterministic": True, "datasets": {"synthetic": {"format": "synth"}},
            "stages": {**UPSTREAM, "train": {"params": train or TRAIN}}}
    path.write_text(yaml.safe_dump(body))
    return path


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("preempt-world")
    run(load_manifest(write_manifest(folder), REG), REG, ["segment"], workers=1, echo=lambda _: None)
    return folder


@pytest.fixture
def site(world: Path, tmp_path: Path) -> Path:
    """Two copies of the world's cache: ``cache`` for the uninterrupted run, ``cacheB`` for the preempted one."""
    for name in ("cache", "cacheB"):
        shutil.copytree(world / "cache", tmp_path / name)
    write_manifest(tmp_path)
    return tmp_path


def train_entry(site: Path, cache: str) -> Entry:
    m = load_manifest(site / "m.yaml", REG, cache_root=site / cache)
    return resolve(m, REG, ["train"])["train"].entry


LAUNCHED: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def _no_leftovers():
    """A failed test leaves no training (or torchrun worker) behind: kill each launch's session."""
    yield
    torch.use_deterministic_algorithms(False)  # the in-process run switched it on
    while LAUNCHED:
        p = LAUNCHED.pop()
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def launch(site: Path, cache: str, *prefix: str) -> subprocess.Popen:
    cmd = [*prefix, "-m", "jdof_pipe.cli.main", "run", "train", "-m", str(site / "m.yaml"),
           "--cache-root", str(site / cache)]
    p = subprocess.Popen(cmd, cwd=site, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         start_new_session=True)
    LAUNCHED.append(p)
    return p


def finish(p: subprocess.Popen) -> str:
    out, _ = p.communicate(timeout=120)
    assert p.returncode == 0, out[-3000:]
    return out


def wait_for_a_step(entry: Entry, p: subprocess.Popen, timeout: float = 60.0) -> None:
    """Until rank 0 has logged an optimiser step (metrics.csv: header + a row)."""
    log, t0 = entry.file("work/metrics.csv"), time.monotonic()
    while not (log.is_file() and log.read_text().count("\n") >= 2):
        if p.poll() is not None:
            pytest.fail(f"training ended before a step was logged: {p.communicate()[0][-2000:]}")
        if time.monotonic() - t0 > timeout:
            p.kill()
            pytest.fail("timed out waiting for a logged step")
        time.sleep(0.002)


def preempted_line(out: str, entry: Entry) -> tuple[int, int]:
    """The one preemption line's (epoch, step); the checkpoint it names is mid-epoch at that step."""
    found = LINE.findall(out)
    assert len(found) == 1, out[-3000:]
    epoch, step, path = int(found[0][0]), int(found[0][1]), Path(found[0][2])
    assert path == entry.file("work/last.pt") and path.is_file()
    assert entry.file(f"work/{MARKER}").read_text() == LINE.search(out).group(0) + "\n"
    assert not entry.is_complete() and not entry.file("checkpoint.pt").exists()
    st = load_checkpoint(path, kind="train")["state"]
    assert (st["epoch"], st["step"]) == (epoch, step)
    assert st["consumed"] > 0 and st["reader"] is not None, st  # stopped mid-epoch, not at an epoch end
    assert read_metrics(entry.file("work/metrics.csv"))[-1]["step"] == step  # no step after the signal's
    return epoch, step


def same_final_state(ref: Entry, resumed: Entry, steps: int) -> None:
    a = load_checkpoint(ref.file("checkpoint.pt"), kind="train")
    b = load_checkpoint(resumed.file("checkpoint.pt"), kind="train")
    for net in ("depth", "pose", "flow"):
        for k, v in a["models"][net].items():
            assert torch.equal(v, b["models"][net][k]), (net, k)
        for i, s in a["optimizers"][net]["state"].items():
            assert all(torch.equal(s[k], b["optimizers"][net]["state"][i][k]) for k in s), (net, i)
    assert a["state"]["step"] == b["state"]["step"] == steps
    assert a["state"]["mask_history"] == b["state"]["mask_history"]
    ra, rb = read_metrics(ref.file("metrics.csv")), read_metrics(resumed.file("metrics.csv"))
    assert [[r[t] for t in LOSS_TERMS] for r in ra] == [[r[t] for t in LOSS_TERMS] for r in rb]
    assert not resumed.file(f"work/{MARKER}").exists() and not resumed.file("work/last.pt").exists()


def test_sigusr2_checkpoints_exits_75_and_the_rerun_matches_an_uninterrupted_run(site: Path) -> None:
    # the uninterrupted reference and the rerun run in this process (saves start-ups; the CLI gives the
    # same bits); the signal's handler is installed only while training runs
    before = signal.getsignal(signal.SIGUSR2)
    run(load_manifest(site / "m.yaml", REG, cache_root=site / "cache"), REG, ["train"], workers=1,
        echo=lambda _: None)
    assert signal.getsignal(signal.SIGUSR2) is before
    ref, entry = train_entry(site, "cache"), train_entry(site, "cacheB")
    p = launch(site, "cacheB", sys.executable)
    wait_for_a_step(entry, p)
    os.kill(p.pid, signal.SIGUSR2)
    out, _ = p.communicate(timeout=60)
    assert p.returncode == EXIT_CODE, out[-3000:]
    epoch, step = preempted_line(out, entry)
    assert epoch == 0 and 1 <= step < 6
    assert "Traceback" not in out and "done in" not in out and "-> complete" not in out
    run(load_manifest(site / "m.yaml", REG, cache_root=site / "cacheB"), REG, ["train"], workers=1,
        echo=lambda _: None)  # the rerun (in this process too)
    same_final_state(ref, entry, steps=12)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from jdof_pipe.train.tensorboard_log import EVENTS

    events = EventAccumulator(str(entry.file(EVENTS)), size_guidance={"scalars": 0})
    events.Reload()  # both attempts' events in one file, each step once (the rerun purged after its checkpoint)
    assert [e.step for e in events.Scalars("ph")] == list(range(1, 13))


@pytest.mark.parametrize("flow_target", ["flownet", "initial"])
def test_a_signal_during_the_mask_refresh_stops_right_after_it(site: Path, monkeypatch: pytest.MonkeyPatch,
                                                              flow_target: str) -> None:
    """In-process: the signal arrives while the masks are refreshed before epoch 1; the run stops
    before epoch 1's first step with the refresh recorded, and the resumed run does not redo it.
    ``flow_target: initial``: the resumed run (whose current masks are the refreshed ones) still
    trains against the flow stage's entry, or its weights would differ from the uninterrupted run's."""
    import jdof_pipe.train.loop as loop

    write_manifest(site, {**TRAIN, "flow_target": flow_target})
    m = load_manifest(site / "m.yaml", REG, cache_root=site / "cache")
    run(m, REG, ["train"], workers=1, echo=lambda _: None)
    refresh, calls = loop.refresh_masks, []

    def signalled_refresh(*args, **kw):
        calls.append(args[4])
        out = refresh(*args, **kw)
        os.kill(os.getpid(), signal.SIGUSR2)  # the handler only sets the flag
        return out

    monkeypatch.setattr(loop, "refresh_masks", signalled_refresh)
    mb = load_manifest(site / "m.yaml", REG, cache_root=site / "cacheB")
    with pytest.raises(SystemExit) as stop:
        run(mb, REG, ["train"], workers=1, echo=lambda _: None)
    assert stop.value.code == EXIT_CODE and calls == [1]
    entry = train_entry(site, "cacheB")
    st = load_checkpoint(entry.file("work/last.pt"), kind="train")["state"]
    assert (st["epoch"], st["step"], st["consumed"], st["refreshed_for"]) == (1, 6, 0, 1)
    assert entry.file(f"work/{MARKER}").read_text().startswith("train: preempted (SIGUSR2) at epoch 1 step 6;")
    run(mb, REG, ["train"], workers=1, echo=lambda _: None)
    assert calls == [1]  # resumed after the refresh
    same_final_state(train_entry(site, "cache"), entry, steps=12)


def test_torchrun_signal_to_one_worker_stops_both_ranks_at_the_same_step(site: Path) -> None:
    write_manifest(site, DDP)
    finish(launch(site, "cache", *TORCHRUN))
    ref, entry = train_entry(site, "cache"), train_entry(site, "cacheB")
    p = launch(site, "cacheB", *TORCHRUN)
    wait_for_a_step(entry, p)
    os.kill(worker_pid(p.pid, rank=1), signal.SIGUSR2)  # rank 1 only: rank 0 learns it from the all_reduce
    out, _ = p.communicate(timeout=60)
    assert p.returncode != 0, out[-3000:]
    epoch, step = preempted_line(out, entry)  # printed and checkpointed by rank 0
    assert epoch == 0 and 1 <= step < 6
    # both ranks' RNG states went into the checkpoint at that step (a collective), and both left
    # through the preemption exit (torchrun may SIGTERM the second to exit once the first has)
    assert len(load_checkpoint(entry.file("work/last.pt"), kind="train")["rng"]) == 2
    codes = dict(re.findall(r"rank\s*: (\d) \(local_rank: \d\)\s+exitcode\s*: (-?\d+)", out))
    assert set(codes) == {"0", "1"} and EXIT_CODE in {int(c) for c in codes.values()}, out[-3000:]
    assert {int(c) for c in codes.values()} <= {EXIT_CODE, -signal.SIGTERM}, out[-3000:]
    finish(launch(site, "cacheB", *TORCHRUN))
    same_final_state(ref, entry, steps=6)


def test_dataloader_workers_ignore_the_signal(world: Path) -> None:
    """SLURM signals every process of the step: a DataLoader worker must not die of it (this
    process leaves SIGUSR2 at its default, terminate, which a forked worker would inherit)."""
    from jdof_pipe.train.ddp import DistEnv
    from jdof_pipe.train.reader import make_loader, make_stream

    m = load_manifest(world / "m.yaml", REG)
    shards = resolve(m, REG, ["shard"])["shard"].entry
    env = DistEnv(0, 1, 0, torch.device("cpu"))
    stream = make_stream(shards, 5, 0, 2, env)
    assert signal.getsignal(signal.SIGUSR2) == signal.SIG_DFL
    it = iter(make_loader(stream, 2, 1, env))
    keys = list(next(it)["key"])
    os.kill(it._workers[0].pid, signal.SIGUSR2)
    time.sleep(0.2)
    assert it._workers[0].is_alive()
    keys += [k for batch in it for k in batch["key"]]
    assert sorted(keys) == sorted(s["key"] for s in make_stream(shards, 5, 0, 2, env))


#: stands in for ``python -m torch.distributed.run ...`` in the sbatch script: a trainer preempted
#: on its own step (the batch shell's trap never fired) exits $FAKE_EXIT, writing the marker if asked
FAKE_PYTHON = """#!/bin/bash
if [ -n "$FAKE_MARKER" ]; then mkdir -p '{entry}/work'; echo "train: preempted" > '{entry}/work/preempted'; fi
exit "$FAKE_EXIT"
"""


@pytest.mark.parametrize("exit_code, marker, requeued", [
    (EXIT_CODE, False, True),  # `jdof-pipe run train` itself (no torchrun in between)
    (1, True, True),  # torchrun reports its workers' 75 as 1: the marker says preempted
    (3, False, False),  # a failure: the stale marker planted before the attempt was removed
])
def test_sbatch_requeues_on_the_preemption_exit_without_its_trap(tmp_path: Path, exit_code: int, marker: bool,
                                                                 requeued: bool) -> None:
    entry = tmp_path / "entry"
    (entry / "work").mkdir(parents=True)
    (entry / "work" / MARKER).write_text("stale\n")
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, text in (("srun", SRUN), ("scontrol", SCONTROL)):
        write_exe(bin_dir / name, text.replace("{d}", str(tmp_path)))
    python = write_exe(tmp_path / "python", FAKE_PYTHON.replace("{entry}", str(entry)))
    spec = replace(distributed_spec(tmp_path, tmp_path / "unused.py", nproc=2, port=29999), python=str(python))
    script = tmp_path / "job.sbatch"
    script.write_text(render_script(spec))
    env = dict(os.environ, PATH=f"{bin_dir}{os.pathsep}{os.environ['PATH']}", SLURM_JOB_ID="77",
               SLURM_JOB_NODELIST="localhost", SLURM_NNODES="1", FAKE_EXIT=str(exit_code),
               FAKE_MARKER="1" if marker else "")
    res = subprocess.run(["bash", str(script)], env=env, capture_output=True, text=True, timeout=30)
    calls = (tmp_path / "calls.log").read_text().splitlines() if (tmp_path / "calls.log").exists() else []
    if requeued:
        assert res.returncode == 0 and calls == ["scontrol requeue 77"], res.stdout + res.stderr
        assert f"workers exited ({exit_code})" in res.stdout
    else:
        assert res.returncode == exit_code and calls == [], res.stdout + res.stderr
