"""FlowNet warm-up: the forward-backward occlusion test on hand-computed fields, the mask cap, a
short pretrain on a known shift, and the ``flow-pretrain`` stage end to end through the runner
(shard -> flow-pretrain -> flow with the produced checkpoint), reproducible from its seed; the
``distill`` objective on a known flow and its stage cycle (the stage through the runner with
``train``'s ``flownet_init``: tests/test_train_init.py)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import yaml

import stages.flow
import stages.flow_pretrain
import stages.shard
from jdof_pipe.checkpoint import load_flownet, save_flownet
from jdof_pipe.data.shard_entry import iter_part_frames
from jdof_pipe.errors import UserError
from jdof_pipe.flow.checkpoint import CheckpointFlow
from jdof_pipe.flow.occlusion import fb_occlusion
from jdof_pipe.flow.distill import distill_step
from jdof_pipe.flow.objectives import metrics
from jdof_pipe.flow.pretrain import PretrainConfig, pretrain_flownet
from jdof_pipe.flow.pretrain_loss import warmup_loss
from jdof_pipe.manifest import load_manifest
from jdof_pipe.models import FlowNet, ModelConfig, UNetConfig
from jdof_pipe.npzio import load_npz
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run

WIDTHS = (4, 8, 16, 32)
SHIFT = (2, -1)  # (dx, dy): frame t+1 at p + SHIFT shows what frame t shows at p
H, W = 64, 192


def _const(h: int, w: int, u: float, v: float) -> torch.Tensor:
    return torch.tensor([u, v]).view(1, 2, 1, 1).expand(1, 2, h, w).clone()


def test_occlusion_thresholds_hand_computed() -> None:
    fw = _const(4, 16, 10.0, 0.0)
    # |f_fw + f_bw|^2 against 0.01 (|f_fw|^2 + |f_bw|^2) + 0.5:
    assert not fb_occlusion(fw, _const(4, 16, -9.0, 0.0)).any()  # 1 <= 0.01 (100 + 81) + 0.5 = 2.31
    assert fb_occlusion(fw, _const(4, 16, -8.0, 0.0)).all()      # 4 > 0.01 (100 + 64) + 0.5 = 2.14
    zero = _const(4, 16, 0.0, 0.0)
    assert not fb_occlusion(zero, _const(4, 16, 0.70, 0.0)).any()  # 0.49 <= 0.0049 + 0.5
    assert fb_occlusion(zero, _const(4, 16, 0.72, 0.0)).all()      # 0.5184 > 0.005184 + 0.5


def test_occlusion_samples_backward_flow_at_the_target() -> None:
    fw = _const(3, 32, 2.0, 0.0)
    bw = _const(3, 32, -2.0, 0.0)
    bw[..., 20:] = torch.tensor([3.0, 0.0]).view(1, 2, 1, 1)  # columns >= 20 disagree
    occ = fb_occlusion(fw, bw)[0, 0]
    assert occ.shape == (3, 32)
    assert not occ[:, :18].any() and occ[:, 18:].all()  # u + 2 >= 20 <=> u >= 18
    assert not fb_occlusion(bw, fw)[0, 0, :, :20].any()  # backward test: t+1 -> t, -2 + 2 = 0


def test_mask_cap_leaves_fully_occluded_images_unmasked() -> None:
    rng = np.random.default_rng(0)
    frames = [torch.from_numpy(rng.random((1, 3, 16, 32), dtype=np.float32)) for _ in range(2)]
    fw = [torch.zeros(1, 2, 16, 32)]
    bw = [_const(16, 32, 0.8, 0.0)]  # every pixel fails the test: 0.64 > 0.0064 + 0.5
    unmasked = warmup_loss(fw, bw, *frames, 0.0, mask_occlusions=False)
    capped = warmup_loss(fw, bw, *frames, 0.0, max_occluded=0.5)
    trusted = warmup_loss(fw, bw, *frames, 0.0, max_occluded=1.0)
    assert unmasked.occluded == capped.occluded == trusted.occluded == 1.0
    assert capped.photometric == pytest.approx(unmasked.photometric) and unmasked.photometric > 0.05
    assert trusted.photometric == 0.0  # all masked: no photometric term (the trap the cap avoids)


def _texture(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """A smooth random RGB texture, uint8 (h, w, 3)."""
    t = cv2.GaussianBlur(rng.random((h, w, 3)).astype(np.float32), (0, 0), 3.0)
    return np.round(255 * (t - t.min()) / (t.max() - t.min())).astype(np.uint8)


def _sequence(rng: np.random.Generator, n: int, margin: int = 16) -> list[np.ndarray]:
    """n frames (H, W, 3): frame k is the texture moved by k * SHIFT."""
    tex = _texture(rng, H + 2 * margin, W + 2 * margin)
    dx, dy = SHIFT
    return [tex[margin - k * dy:margin - k * dy + H, margin - k * dx:margin - k * dx + W] for k in range(n)]


def _chw(frames: list[np.ndarray]) -> torch.Tensor:
    return torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2).contiguous()


def test_short_pretrain_learns_the_shift_both_ways(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    pairs = [_sequence(rng, 2) for _ in range(4)]
    cur, nxt = _chw([p[0] for p in pairs]), _chw([p[1] for p in pairs])
    torch.manual_seed(0)
    net = FlowNet(WIDTHS, 3)
    rows = pretrain_flownet(net, lambda e: ((cur[i:i + 2], nxt[i:i + 2]) for i in (0, 2)),
                            PretrainConfig(epochs=100, lr=2e-3, smoothness=0.1, max_steps=60), torch.device("cpu"))
    assert len(rows) == 60 and [r["step"] for r in rows] == list(range(60)) and rows[-1]["epoch"] == 29
    first, last = rows[0]["photometric"], np.mean([r["photometric"] for r in rows[-5:]])
    assert last < 0.25 * first, (first, last)
    path = tmp_path / "warm.pt"
    save_flownet(path, net, ModelConfig(flow=UNetConfig(WIDTHS), num_scales=3))
    t, t1 = _sequence(np.random.default_rng(99), 2)  # a texture it has not seen
    d = np.array(SHIFT, np.float32)
    flow = CheckpointFlow(path, "cpu")
    fwd, bwd = flow(t, t1).mean(axis=(0, 1)), flow(t1, t).mean(axis=(0, 1))
    assert np.linalg.norm(fwd - d) < 0.4 * np.linalg.norm(d), fwd  # from 0 (untrained) towards (2, -1)
    assert np.linalg.norm(bwd + d) < 0.4 * np.linalg.norm(d), bwd  # and the reverse pair towards -d


# -- the stage through the runner, on a tiny KITTI raw tree --------------------------------------

DATE, DRIVE = "2011_09_26", "2011_09_26_drive_0001_sync"
REG = Registry({"shard": stages.shard.STAGE, "flow": stages.flow.STAGE,
                "flow-pretrain": stages.flow_pretrain.STAGE})
MODELS = {"preset": "demo", "flow": {"widths": list(WIDTHS)}, "num_scales": 3}


def _kitti_tree(root: Path, frames: list[np.ndarray]) -> None:
    data = root / DATE / DRIVE / "image_02" / "data"
    data.mkdir(parents=True)
    for k, f in enumerate(frames):
        assert cv2.imwrite(str(data / f"{k:010d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    p = f"1.0e+02 0 {(W - 1) / 2} 0 0 1.0e+02 {(H - 1) / 2} 0 0 0 1 0"
    (root / DATE / "calib_cam_to_cam.txt").write_text(f"S_rect_02: {W} {H}\nP_rect_02: {p}\n")


def _manifest(tmp: Path, pretrain: dict, flow: dict | None = None, cache: str = "cache"):
    stages_ = {"shard": {"params": {"dataset": "kitti", "split": "tiny", "width": W, "height": H,
                                    "image_format": "png", "samples_per_shard": 2}},
               "flow-pretrain": {"params": {"models": MODELS, "epochs": 2, "batch_size": 2, "device": "cpu",
                                            **pretrain}}}
    if flow is not None:
        stages_["flow"] = {"params": flow}
    m = tmp / f"{cache}-{len(list(tmp.glob('*.yaml')))}.yaml"
    m.write_text(yaml.safe_dump({"cache_root": cache, "seed": 7, "datasets": {"kitti": {
        "format": "kitti_raw", "root": "kitti"}}, "splits": {"tiny": "split.txt"}, "stages": stages_}))
    return load_manifest(m, REG)


def _quiet(_: str) -> None:
    pass


@pytest.fixture()
def tiny_kitti(tmp_path: Path) -> Path:
    _kitti_tree(tmp_path / "kitti", _sequence(np.random.default_rng(5), 6))
    (tmp_path / "split.txt").write_text("".join(f"{DATE}/{DRIVE} {k} l\n" for k in range(1, 5)))
    return tmp_path


def test_stage_end_to_end_reproducible_and_read_by_flow_stage(tiny_kitti: Path) -> None:
    man = _manifest(tiny_kitti, {"max_steps": 3})
    run(man, REG, ["flow-pretrain"], workers=1, echo=_quiet)
    entry = resolve(man, REG)["flow-pretrain"].entry
    assert entry.is_complete()
    ckpt = entry.file("flownet.pt")
    with open(entry.file("metrics.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == list(metrics("photometric")) and [int(r["step"]) for r in rows] == [0, 1, 2]
    assert [int(r["epoch"]) for r in rows] == [0, 0, 1]  # 4 triplets, 2 per step
    summary = json.loads(entry.file("summary.json").read_text())
    assert (summary["steps"], summary["samples"], summary["seed"]) == (3, 6, 7)
    assert summary["shards_key"] == resolve(man, REG)["shard"].key
    assert [e["steps"] for e in summary["epochs"]] == [2, 1]
    net = load_flownet(ckpt)
    assert net.unet.widths == list(WIDTHS) and net.num_scales == 3

    # same inputs and seed in another cache: the same bytes; another seed: other weights
    again = _manifest(tiny_kitti, {"max_steps": 3}, cache="again")
    run(again, REG, ["flow-pretrain"], workers=1, echo=_quiet)
    other_entry = resolve(again, REG)["flow-pretrain"].entry
    assert other_entry.file("flownet.pt").read_bytes() == ckpt.read_bytes()
    assert other_entry.file("metrics.csv").read_bytes() == entry.file("metrics.csv").read_bytes()
    reseeded = _manifest(tiny_kitti, {"max_steps": 3, "seed_offset": 1})
    run(reseeded, REG, ["flow-pretrain"], workers=1, echo=_quiet)
    assert resolve(reseeded, REG)["flow-pretrain"].entry.file("flownet.pt").read_bytes() != ckpt.read_bytes()

    # the flow stage reads the checkpoint: float16 flow per shard equal to CheckpointFlow's
    with_flow = _manifest(tiny_kitti, {"max_steps": 3}, flow={"source": "checkpoint", "checkpoint": str(ckpt),
                                                              "device": "cpu", "batch_size": 3})
    run(with_flow, REG, ["flow"], workers=1, echo=_quiet)
    nodes = resolve(with_flow, REG)
    flow_entry, shard_entry = nodes["flow"].entry, nodes["shard"].entry
    assert flow_entry.is_complete() and flow_entry.parts() == ["000000", "000001"]
    direct = CheckpointFlow(ckpt, "cpu")
    keys = []
    for part in flow_entry.parts():
        flows = load_npz(flow_entry.file(f"flow/{part}.npz"))
        for s in iter_part_frames(shard_entry, part):
            keys.append(s["key"])
            assert flows[s["key"]].dtype == np.float16 and flows[s["key"]].shape == (H, W, 2)
            np.testing.assert_allclose(flows[s["key"]], direct(s["cur"], s["next"]), rtol=1e-3, atol=1e-3)
    assert keys == [f"{DRIVE}_{k:010d}_l" for k in range(1, 5)]


def test_bad_params_are_user_errors(tiny_kitti: Path) -> None:
    with pytest.raises(UserError, match="models.flow.widths"):
        _manifest(tiny_kitti, {"models": {"preset": "demo", "flow": {"widths": [4, 8]}}})
    with pytest.raises(UserError, match="max_occluded"):
        _manifest(tiny_kitti, {"max_occluded": 1.5})
    with pytest.raises(UserError, match="device"):
        run(_manifest(tiny_kitti, {"device": "gpu0", "max_steps": 1}), REG, ["flow-pretrain"], workers=1,
            echo=_quiet)


# -- DDP: two gloo ranks with one pair each take the steps one process takes with two -------------

def _write_shards(tmp: Path) -> list[str]:
    from jdof_pipe.data.shardfmt import TripletSample
    from jdof_pipe.data.tarwriter import write_shard

    rng = np.random.default_rng(11)
    paths = []
    for k in range(2):
        items = []
        for i in range(2):
            t, t1 = _sequence(rng, 2)
            items.append(TripletSample(f"s{k}{i}", t, t, t1, np.eye(3), {}))
        paths.append(str(tmp / f"{k}.tar"))
        write_shard(paths[-1], items, image_format="png")
    return paths


def _train_from_shards(paths: list[str], batch_size: int) -> FlowNet:
    from jdof_pipe.flow.pretrain import shard_pairs

    torch.manual_seed(4)
    net = FlowNet(WIDTHS, 3)
    model = torch.nn.parallel.DistributedDataParallel(net) if torch.distributed.is_initialized() else net
    pretrain_flownet(model, lambda e: shard_pairs(paths, [2, 2], batch_size, seed=3, epoch=e),
                     PretrainConfig(epochs=1, lr=1e-3, smoothness=0.1), torch.device("cpu"))
    return net


def _rank_main(rank: int, tmp: str, paths: list[str]) -> None:
    torch.set_num_threads(1)
    torch.distributed.init_process_group("gloo", init_method=f"file://{tmp}/rendezvous", rank=rank, world_size=2)
    try:
        net = _train_from_shards(paths, batch_size=1)
        torch.save(net.state_dict(), f"{tmp}/rank{rank}.pt")
    finally:
        torch.distributed.destroy_process_group()


def test_ddp_two_ranks_match_one_process(tmp_path: Path) -> None:
    paths = _write_shards(tmp_path)
    torch.multiprocessing.spawn(_rank_main, args=(str(tmp_path), paths), nprocs=2, join=True)
    ranks = [torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in (0, 1)]
    single = _train_from_shards(paths, batch_size=2).state_dict()
    torch.manual_seed(4)
    init = FlowNet(WIDTHS, 3).state_dict()
    for name, value in single.items():
        assert torch.equal(ranks[0][name], ranks[1][name]), name  # DDP keeps the ranks in step
        torch.testing.assert_close(ranks[0][name], value, rtol=1e-4, atol=2e-5)  # other data: ~2e-3
    assert any(not torch.equal(single[n], init[n]) for n in single)  # the 2 steps changed the weights


# -- the distill objective: regress a cached flow ------------------------------------------------

def test_distill_learns_a_known_flow_and_checks_the_target_shape() -> None:
    rng = np.random.default_rng(2)
    pairs = [_sequence(rng, 2) for _ in range(4)]
    cur, nxt = _chw([p[0] for p in pairs]), _chw([p[1] for p in pairs])
    target = _const(H, W, *SHIFT).expand(4, 2, H, W).contiguous()
    torch.manual_seed(0)
    net = FlowNet(WIDTHS, 3)
    rows = pretrain_flownet(net, lambda e: ((cur[i:i + 2], nxt[i:i + 2], target[i:i + 2]) for i in (0, 2)),
                            PretrainConfig(epochs=100, lr=2e-3, smoothness=0.1, max_steps=40, objective="distill"),
                            torch.device("cpu"))
    assert list(rows[0]) == list(metrics("distill")) and len(rows) == 40
    assert rows[0]["target_px"] == pytest.approx(float(np.hypot(*SHIFT)), rel=1e-6)
    assert rows[0]["epe"] == pytest.approx(rows[0]["target_px"], rel=0.05)  # the untrained net outputs ~0
    last = np.mean([r["epe"] for r in rows[-5:]])
    assert last < 0.25 * rows[0]["epe"], (rows[0]["epe"], last)
    with pytest.raises(ValueError, match="does not fit"):
        distill_step(net, torch.optim.Adam(net.parameters()), cur[:2], nxt[:2], target[:1])
    with pytest.raises(ValueError, match="needs"):
        pretrain_flownet(net, lambda e: [(cur[:2], nxt[:2])], PretrainConfig(epochs=1, lr=1e-3, smoothness=0.0,
                                                                            objective="distill"), torch.device("cpu"))


def test_distill_from_a_flow_stage_fed_by_it_is_a_stage_cycle(tiny_kitti: Path) -> None:
    man = _manifest(tiny_kitti, {"objective": "distill"}, flow={"source": "pretrain"})
    with pytest.raises(UserError, match="stage cycle: flow -> flow-pretrain -> flow"):
        resolve(man, REG, ["flow"])
    with pytest.raises(UserError, match="objective"):
        _manifest(tiny_kitti, {"objective": "supervised"})
