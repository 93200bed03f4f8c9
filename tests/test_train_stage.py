"""The ``train`` stage end to end on a tiny world built by the real stages (synth -> shard -> flow
(DIS) -> segment): outputs and mask refresh, the monodepth2 baseline, kill -9 and exact resume,
and a 2-process torchrun (gloo) run that matches a single process with the same global batch."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from jdof_pipe.cache.entry import Entry
from jdof_pipe.cache.store import unreferenced
from jdof_pipe.checkpoint import load_checkpoint, load_flownet
from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.train.metrics_log import LOSS_TERMS, read_metrics
from tests.helpers import REG, STAGE_NETS, UPSTREAM, cli_env, quiet

TINY = STAGE_NETS
BASE = {"epochs": 2, "batch_size": 2, "refresh_every": 1, "checkpoint_every": 1, "num_workers": 0,
        "device": "cpu", "models": TINY}


def manifest(folder: Path, deterministic: bool, **train: object) -> Path:
    path = folder / f"m-{len(list(folder.glob('m-*.yaml')))}.yaml"
    body = {"cache_root": "cache", "seed": 3, "deterministic": deterministic,
            "datasets": {"synthetic": {"format": "synth"}},
            "stages": {**UPSTREAM, "train": {"params": {**BASE, **train}}}}
    path.write_text(yaml.safe_dump(body))
    return path


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder whose ``cache/`` holds complete synth, shard, flow and segment entries."""
    folder = tmp_path_factory.mktemp("train-world")
    m = load_manifest(manifest(folder, False), REG)
    run(m, REG, ["segment"], workers=1, echo=quiet)
    return folder


@pytest.fixture
def site(world: Path, tmp_path: Path) -> Path:
    """A private copy of the world (its own cache root)."""
    shutil.copytree(world / "cache", tmp_path / "cache")
    return tmp_path


@pytest.fixture(autouse=True)
def _torch_switches():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
    torch.use_deterministic_algorithms(False)


def train_entry(m_path: Path, cache: Path | None = None) -> Entry:
    m = load_manifest(m_path, REG, cache_root=cache)
    return resolve(m, REG, ["train"])["train"].entry


def cli(site: Path, m: Path, cache: str, *prefix: str) -> subprocess.Popen:
    if "train" not in Registry.from_entry_points().names():
        pytest.fail("the train stage is not registered: add  train = \"stages.train:STAGE\"  under "
                    "[project.entry-points.\"jdof_pipe.stages\"] in pyproject.toml and `pip install --no-deps -e .`")
    cmd = [*prefix, "-m", "jdof_pipe.cli.main", "run", "train", "-m", str(m), "--cache-root", str(site / cache)]
    return subprocess.Popen(cmd, cwd=site, env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def finish(p: subprocess.Popen, timeout: float = 120) -> str:
    out, _ = p.communicate(timeout=timeout)
    assert p.returncode == 0, out[-3000:]
    return out


def test_outputs_and_mask_refresh(site: Path) -> None:
    m_path = manifest(site, False)
    m = load_manifest(m_path, REG)
    reports = run(m, REG, ["train"], workers=1, echo=quiet)
    assert reports[-1].complete
    nodes = resolve(m, REG, ["train"])
    entry, first_masks = nodes["train"].entry, nodes["segment"].entry
    for name in ("checkpoint.pt", "flownet.pt", "metrics.csv", "curves.png", "summary.json"):
        assert entry.file(name).is_file(), name
    summary = json.loads(entry.file("summary.json").read_text())
    refreshed = summary["mask_entries"]["1"]
    assert summary["mask_entries"]["0"] == first_masks.key and refreshed != first_masks.key
    (fs, flow_key), (ss, seg_key) = summary["produces"]
    assert (fs, ss, seg_key) == ("flow", "segment", refreshed)
    flow_entry, seg_entry = Entry(m.cache_root, "flow", flow_key), Entry(m.cache_root, "segment", seg_key)
    assert flow_entry.is_complete() and seg_entry.is_complete()
    assert flow_entry.meta()["params"]["source"] == "checkpoint"
    assert seg_entry.meta()["inputs"]["flow"]["key"] == flow_key
    # the refresh ran the FlowNet as it was after epoch 0: its export is what the flow entry hashed
    export = Path(flow_entry.meta()["params"]["checkpoint"])
    assert flow_entry.meta()["extra"]["checkpoint_sha256"] == hashlib.sha256(export.read_bytes()).hexdigest()
    rows = read_metrics(entry.file("metrics.csv"))
    assert [r["step"] for r in rows] == [1, 2, 3, 4]  # 2 epochs of ceil(4 / 2) steps
    assert [r["mask_entry"] for r in rows] == [first_masks.key] * 2 + [refreshed] * 2
    assert all(r["lr_pose"] == 1e-4 and r["lr_depth"] == 1e-3 for r in rows)
    ck = load_checkpoint(entry.file("checkpoint.pt"), kind="train")
    assert ck["state"]["step"] == 4 and ck["state"]["mask_history"] == summary["mask_entries"]
    a, b = load_flownet(entry.file("checkpoint.pt")), load_flownet(entry.file("flownet.pt"))
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))
    assert not entry.file("work/last.pt").exists()  # the resume checkpoint is dropped once complete
    assert entry.meta()["summary"]["produces"] == summary["produces"]
    # `cache gc` on this manifest keeps the refresh's entries, which no resolve reaches
    doomed = {(e.stage, e.key) for e in unreferenced(m.cache_root, {(n.name, n.key) for n in nodes.values()})}
    assert ("flow", flow_key) not in doomed and ("segment", seg_key) not in doomed


def test_loss_probe_scores_the_initial_and_final_nets_and_leaves_training_alone(site: Path) -> None:
    from jdof_pipe.models import JointNets
    from jdof_pipe.train.config import TrainConfig
    from jdof_pipe.train.ddp import DistEnv
    from jdof_pipe.train.probe import probe_batches, probe_terms
    from jdof_pipe.train.rng import seed_all

    m_path = manifest(site, False, probe_samples=3)
    m = load_manifest(m_path, REG)
    run(m, REG, ["train"], workers=1, echo=quiet)
    nodes = resolve(m, REG, ["train"])
    entry, shards, first_masks = nodes["train"].entry, nodes["shard"].entry, nodes["segment"].entry
    probe = json.loads(entry.file("summary.json").read_text())["probe"]
    assert probe["samples"] == 3 and probe["mask_entry"] == first_masks.key
    cfg = TrainConfig.from_params(nodes["train"].params)
    solo, rank1 = DistEnv(0, 1, 0, torch.device("cpu")), DistEnv(1, 2, 1, torch.device("cpu"))
    batches = probe_batches(shards, 3, cfg, solo, first_masks, None)
    keys = [k for b in batches for k in b["key"]]
    assert len(keys) == 3 and keys == [k for b in probe_batches(shards, 3, cfg, rank1, first_masks, None)
                                       for k in b["key"]]
    # reading the probe leaves the random streams alone (a DataLoader draws its base seed)
    torch.manual_seed(0)
    ref = torch.rand(3)
    torch.manual_seed(0)
    probe_batches(shards, 3, cfg, solo, first_masks, None)
    assert torch.equal(torch.rand(3), ref)
    # the initial record is the untrained nets (seed 3) on those samples, the final one the saved nets
    seed_all(3)
    untrained = JointNets(cfg.models)
    trained = JointNets(cfg.models)
    models = load_checkpoint(entry.file("checkpoint.pt"), kind="train")["models"]
    for name in ("depth", "pose", "flow"):
        getattr(trained, name).load_state_dict(models[name])
    for nets, record in ((untrained, probe["initial"]), (trained, probe["final"])):
        got = probe_terms(nets, batches, cfg, solo)
        assert set(got) == {"ph", "flow_dp", "flow_net", "smooth", "total"}
        for t, v in got.items():
            assert v == pytest.approx(record[t], rel=1e-5, abs=1e-7), t
    assert probe["final"]["ph"] != probe["initial"]["ph"]
    # the probe changes no weight: the same run without it ends with the same nets
    off_path = manifest(site, False, probe_samples=0)
    run(load_manifest(off_path, REG), REG, ["train"], workers=1, echo=quiet)
    off = train_entry(off_path)
    assert json.loads(off.file("summary.json").read_text())["probe"] is None
    other = load_checkpoint(off.file("checkpoint.pt"), kind="train")["models"]
    for name in ("depth", "pose", "flow"):
        for k, v in models[name].items():
            assert torch.equal(v, other[name][k]), (name, k)


@pytest.mark.parametrize("mode", ["cached", "initial"])
def test_cached_flow_target_follows_the_masks_or_stays_initial(site: Path, monkeypatch, mode: str) -> None:
    """``flow_target: cached``: epoch 0's L_flow target is the flow stage's (DIS) entry, epoch 1's the
    refreshed FlowNet's entry; ``initial``: the flow stage's entry in both epochs (the masks still
    refresh) -- sample for sample, the arrays the step received."""
    import jdof_pipe.train.step as step_mod

    seen: list[tuple[list[str], torch.Tensor]] = []
    real = step_mod.joint_objectives

    def spy(out, frames_t, frames_t1, K, regions, config, flow_target=None, flow_valid=None):
        assert flow_target is not None and flow_valid is None  # these flow entries have no fb_check
        seen.append((list(current_keys), flow_target.clone()))
        return real(out, frames_t, frames_t1, K, regions, config, flow_target, flow_valid)

    current_keys: list[str] = []
    real_paper = step_mod.paper_objectives

    def paper(nets, batch, *a, **k):
        current_keys[:] = batch.keys
        return real_paper(nets, batch, *a, **k)

    monkeypatch.setattr(step_mod, "joint_objectives", spy)
    monkeypatch.setattr(step_mod, "paper_objectives", paper)
    m = load_manifest(manifest(site, False, flow_target=mode, probe_samples=0), REG)  # training steps only
    run(m, REG, ["train"], workers=1, echo=quiet)
    nodes = resolve(m, REG, ["train"])
    summary = json.loads(nodes["train"].entry.file("summary.json").read_text())
    (_, refreshed_flow), _ = summary["produces"]
    assert len(seen) == 4  # 2 epochs x 2 steps
    for i, (keys, target) in enumerate(seen):
        refreshed = i >= 2 and mode == "cached"
        flow_entry = Entry(m.cache_root, "flow", refreshed_flow) if refreshed else nodes["flow"].entry
        arrays = {}
        for part in flow_entry.parts():
            with np.load(flow_entry.file(f"flow/{part}.npz"), allow_pickle=False) as z:
                arrays.update({k: z[k] for k in z.files})
        for key, t in zip(keys, target):
            assert np.array_equal(t.permute(1, 2, 0).numpy(), arrays[key].astype(np.float32)), (i, key)
    assert summary["mask_entries"]["1"] != summary["mask_entries"]["0"]  # the masks refreshed either way


def test_monodepth2_baseline_needs_no_masks(site: Path) -> None:
    m_path = manifest(site, False, method="monodepth2", epochs=1)
    m = load_manifest(m_path, REG)
    nodes = resolve(m, REG, ["train"])
    assert nodes["train"].inputs == {"shards": "shard"} and "segment" not in nodes
    run(m, REG, ["train"], workers=1, echo=quiet)
    summary = json.loads(nodes["train"].entry.file("summary.json").read_text())
    assert summary["mask_entries"] == {"0": "-"} and summary["produces"] == []
    assert summary["final_epoch"]["smooth"] > 0 and summary["final_epoch"]["regions_per_sample"] == 1.0


def _wait(cond, p: subprocess.Popen, what: str, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while not cond():
        if p.poll() is not None:
            pytest.fail(f"training ended before {what}: {p.communicate()[0][-2000:]}")
        if time.monotonic() - t0 > timeout:
            p.kill()
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.005)


def _kill(p: subprocess.Popen) -> None:
    os.kill(p.pid, signal.SIGKILL)
    p.communicate(timeout=30)


def test_kill_9_then_resume_gives_the_uninterrupted_weights(site: Path) -> None:
    shutil.copytree(site / "cache", site / "cacheB")
    # 3 epochs x 4 steps; masks refreshed before epoch 2; the weight average and the cosine schedule
    # must resume too (checkpoint.pt's models are the average, raw_models the optimised weights)
    m = manifest(site, True, epochs=3, batch_size=1, refresh_every=2, ema_decay=0.9, lr_schedule="cosine")
    finish(cli(site, m, "cache", sys.executable))
    ref, resumed = train_entry(m, site / "cache"), train_entry(m, site / "cacheB")
    last = resumed.file("work/last.pt")

    p = cli(site, m, "cacheB", sys.executable)  # 1st kill: at the first work checkpoint
    _wait(last.exists, p, "the first checkpoint")
    _kill(p)
    first = load_checkpoint(last, kind="train")["state"]
    p = cli(site, m, "cacheB", sys.executable)  # 2nd kill: after the refresh, mid-way through epoch 2
    export = resumed.file("work/refresh/flownet-epoch0002.pt")
    _wait(export.exists, p, "the refresh")
    ino = last.stat().st_ino
    _wait(lambda: last.stat().st_ino != ino, p, "a checkpoint after the refresh")
    _kill(p)
    second = load_checkpoint(last, kind="train")["state"]
    assert not resumed.is_complete()
    assert 1 <= first["step"] < second["step"] < 12 and second["refreshed_for"] == 2
    finish(cli(site, m, "cacheB", sys.executable))

    a = load_checkpoint(ref.file("checkpoint.pt"), kind="train")
    b = load_checkpoint(resumed.file("checkpoint.pt"), kind="train")
    for net in ("depth", "pose", "flow"):
        for k, v in a["models"][net].items():
            assert torch.equal(v, b["models"][net][k]), (net, k)
        for k, v in a["raw_models"][net].items():
            assert torch.equal(v, b["raw_models"][net][k]), (net, k)
        for i, s in a["optimizers"][net]["state"].items():
            assert all(torch.equal(s[k], b["optimizers"][net]["state"][i][k]) for k in s)
    assert any(not torch.equal(v, a["raw_models"]["depth"][k]) for k, v in a["models"]["depth"].items())
    flownet = load_checkpoint(ref.file("flownet.pt"), kind="flownet")
    assert all(torch.equal(v, flownet["state_dict"][k]) for k, v in a["models"]["flow"].items())
    assert a["state"]["mask_history"] == b["state"]["mask_history"]
    assert a["state"]["step"] == b["state"]["step"] == 12
    ra, rb = read_metrics(ref.file("metrics.csv")), read_metrics(resumed.file("metrics.csv"))
    assert [[r[t] for t in LOSS_TERMS] for r in ra] == [[r[t] for t in LOSS_TERMS] for r in rb]


def test_torchrun_two_gloo_ranks_match_one_process(site: Path) -> None:
    two = manifest(site, True, batch_size=1)  # 2 ranks x 1 sample = one process x 2 samples
    one = manifest(site, True, batch_size=2)
    torchrun = (sys.executable, "-m", "torch.distributed.run", "--standalone", "--nnodes", "1",
                "--nproc_per_node", "2")
    out = finish(cli(site, two, "cache", *torchrun))
    finish(cli(site, one, "cache", sys.executable))
    e2, e1 = train_entry(two, site / "cache"), train_entry(one, site / "cache")
    assert e2.is_complete(), out[-2000:]
    s2 = json.loads(e2.file("summary.json").read_text())
    s1 = json.loads(e1.file("summary.json").read_text())
    assert s2["steps"] == s1["steps"] == 4  # each rank: 2 samples per epoch, 1 per step
    assert set(s2["mask_entries"]) == {"0", "1"} and len(s2["produces"]) == 2
    a = load_checkpoint(e2.file("checkpoint.pt"), kind="train")["models"]
    b = load_checkpoint(e1.file("checkpoint.pt"), kind="train")["models"]
    worst = max(float((a[n][k] - b[n][k]).abs().max()) for n in a for k in a[n])
    key = next(iter(a["depth"]))
    moved = float((a["depth"][key] - load_init("depth", key)).abs().max())
    assert worst < 1e-4 and moved > 1e-3, (worst, moved)  # ~3e-7 vs ~4e-3 measured


def load_init(net: str, key: str) -> torch.Tensor:
    """The initial weights both runs start from (seed 3 + seed_offset 0)."""
    from jdof_pipe.models import JointNets, ModelConfig
    from jdof_pipe.train.rng import seed_all

    seed_all(3)
    return getattr(JointNets(ModelConfig.from_dict(TINY)), net).state_dict()[key]
