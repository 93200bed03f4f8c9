"""Elastic resume (issue 21 item 3): a train run checkpointed on N ranks resumes on M and sees every
remaining sample of the epoch exactly once, in the epoch's global order; 2 -> 1 reproduces the
uninterrupted one-rank run's sample order exactly. Stream level (pure) and train level (torchrun,
gloo, SIGUSR2 preemption)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from itertools import islice
from pathlib import Path

import numpy as np
import pytest
import yaml

from jdof_pipe.data.shardfmt import TripletSample
from jdof_pipe.data.stream import TripletStream
from jdof_pipe.data.tarwriter import write_shard
from jdof_pipe.manifest import load_manifest
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.train.sample_log import read_samples
from tests.helpers import REG, STAGE_NETS, UPSTREAM_12 as UPSTREAM, cli_env, quiet, worker_pid


def _shards(tmp: Path, counts: list[int]) -> list[str]:
    paths, n = [], 0
    for k, c in enumerate(counts):
        items = [TripletSample(f"s{n + i:03d}", *(np.full((4, 6, 3), n + i, np.uint8),) * 3, np.eye(3), {})
                 for i in range(c)]
        paths.append(str(tmp / f"{k}.tar"))
        write_shard(paths[-1], items)
        n += c
    return paths


@pytest.mark.parametrize("n,old,new,batch,steps", [(13, 2, 1, 2, 2), (13, 1, 2, 2, 3), (12, 3, 2, 1, 2),
                                                   (11, 2, 3, 2, 1), (13, 2, 1, 3, 0)])
def test_stream_resumed_on_another_world_size_yields_the_rest_once_in_global_order(
        tmp_path: Path, n: int, old: int, new: int, batch: int, steps: int) -> None:
    counts = [n // 2, n - n // 2]
    paths = _shards(tmp_path, counts)
    ref = [s["key"] for s in TripletStream(paths, counts, seed=4, epoch=2, rank=0, world_size=1)]
    heads = []
    for r in range(old):  # each old rank consumed ``steps`` batches
        ds = TripletStream(paths, counts, seed=4, epoch=2, rank=r, world_size=old)
        heads.append([s["key"] for s in islice(iter(ds), steps * batch)])
        if r == 0:
            state = ds.state_dict()
    head = [heads[r][i] for i in range(steps * batch) for r in range(old)]  # global order: by position
    rests = []
    for r in range(new):
        ds = TripletStream(paths, counts, seed=4, rank=r, world_size=new)
        ds.load_state_dict(state)
        rests.append([(s["key"], s["padded"], s["index"]) for s in ds])
    real = [k for rest in rests for k, padded, _ in rest if not padded]
    assert sorted(head + real) == sorted(ref)  # every sample exactly once
    if new == 1:
        assert head + real == ref  # the uninterrupted one-rank run's order
    per = -(-(n - len(head)) // new)
    assert all(len(rest) == per for rest in rests)  # equal step counts on every new rank (pad)


# ------------------------------------------------------------------------------------ train level
TRAIN = {"epochs": 2, "batch_size": 1, "refresh_every": 0, "checkpoint_every": 0, "num_workers": 0,
         "device": "cpu", "models": STAGE_NETS, "sample_log": True}
TORCHRUN = (sys.executable, "-m", "torch.distributed.run", "--standalone", "--nnodes", "1", "--nproc_per_node", "2")


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("elastic")
    (folder / "m.yaml").write_text(yaml.safe_dump({
        "cache_root": "cache", "seed": 5, "deterministic": True, "datasets": {"synthetic": {"format": "synth"}},
        "stages": {**UPSTREAM, "train": {"params": TRAIN}}}))
    man = load_manifest(folder / "m.yaml", REG)
    run(man, REG, ["segment"], workers=1, echo=quiet)
    run(man, REG, ["train"], workers=1, echo=quiet)  # the uninterrupted one-rank reference
    return folder


def _entry(folder: Path, cache: Path):
    return resolve(load_manifest(folder / "m.yaml", REG, cache_root=str(cache)), REG, ["train"])["train"].entry


def _launch(folder: Path, cache: Path, *prefix: str) -> subprocess.Popen:
    return subprocess.Popen([*prefix, "-m", "jdof_pipe.cli.main", "run", "train", "-m", str(folder / "m.yaml"),
                             "--cache-root", str(cache)], cwd=folder, env=cli_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


def _preempt_after_a_step(p: subprocess.Popen, entry, torchrun: bool) -> str:
    log, t0 = entry.file("work/metrics.csv"), time.monotonic()
    while not (log.is_file() and log.read_text().count("\n") >= 2):
        assert p.poll() is None, p.communicate()[0][-3000:]
        assert time.monotonic() - t0 < 120, "no step logged"
        time.sleep(0.002)
    os.kill(worker_pid(p.pid, rank=1) if torchrun else p.pid, signal.SIGUSR2)
    out, _ = p.communicate(timeout=120)
    assert "preempted (SIGUSR2)" in out, out[-3000:]
    return out


def _copy_upstream(world: Path, cache: Path) -> None:
    import shutil

    shutil.copytree(world / "cache", cache, ignore=lambda d, names: ["train"] if Path(d) == world / "cache" else [])


def _epoch_keys(rows: list[dict[str, str]], epoch: int) -> list[tuple[str, bool]]:
    """One epoch's samples in global order: by step, then rank (the round-robin dealing)."""
    mine = [r for r in rows if int(r["epoch"]) == epoch]
    mine.sort(key=lambda r: (int(r["step"]), int(r["rank"])))
    return [(r["key"], r["padded"] == "1") for r in mine]


def test_two_ranks_preempted_resume_on_one_in_the_one_rank_order(world: Path, tmp_path: Path) -> None:
    ref = read_samples(_entry(world, world / "cache").file("samples.csv"))
    cache = tmp_path / "cache"
    _copy_upstream(world, cache)
    entry = _entry(world, cache)
    p = _launch(world, cache, *TORCHRUN)
    _preempt_after_a_step(p, entry, True)
    res = subprocess.run([sys.executable, "-m", "jdof_pipe.cli.main", "run", "train", "-m", str(world / "m.yaml"),
                          "--cache-root", str(cache)], cwd=world, env=cli_env(), capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "resuming a checkpoint of 2 rank(s) on 1" in res.stderr
    got = read_samples(entry.file("samples.csv"))
    assert {r["rank"] for r in got if r["epoch"] == "0"} == {"0", "1"}  # the first part ran on two ranks
    for epoch in (0, 1):
        assert _epoch_keys(got, epoch) == _epoch_keys(ref, epoch)  # the exact one-rank order, no padding


def test_one_rank_preempted_resumes_on_two_seeing_the_rest_once(world: Path, tmp_path: Path) -> None:
    ref = read_samples(_entry(world, world / "cache").file("samples.csv"))
    cache = tmp_path / "cache"
    _copy_upstream(world, cache)
    entry = _entry(world, cache)
    p = _launch(world, cache, sys.executable)
    _preempt_after_a_step(p, entry, False)
    p = _launch(world, cache, *TORCHRUN)
    out, _ = p.communicate(timeout=300)
    assert p.returncode == 0, out[-3000:]
    assert "resuming a checkpoint of 1 rank(s) on 2" in out
    rows = read_samples(entry.file("samples.csv"))
    assert {r["rank"] for r in rows if r["epoch"] == "0"} == {"0", "1"}
    got = _epoch_keys(rows, 0)
    want = [k for k, _ in _epoch_keys(ref, 0)]
    real = [k for k, padded in got if not padded]
    assert real == want  # every sample of the epoch exactly once, in the epoch's global order
    assert len(got) - len(real) <= 1  # at most one repeat pads the rest to the two ranks (flagged)
