"""The flow stage's ``rigid: true``: a train checkpoint whose DepthNet and PoseNet output known constants
gives the rigid flow of that depth and pose with each sample's own K; and the errors a user can cause."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from jdof_pipe.checkpoint import save_flownet, save_nets
from jdof_pipe.data.shard_entry import iter_part_frames
from jdof_pipe.derive import build_entry
from jdof_pipe.errors import UserError
from jdof_pipe.flow.dis import DisFlow
from jdof_pipe.geometry import flow_from_depth_pose
from jdof_pipe.manifest import load_manifest
from jdof_pipe.models import FlowNet, JointNets, ModelConfig, PoseConfig, UNetConfig
from jdof_pipe.npzio import load_npz
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import derived_node
from stages.flow import STAGE as FLOW
from tests.scenes import rot_y
from tests.toy_entries import PART, shard_entry

W, H = 96, 64
CONFIG = ModelConfig(depth=UNetConfig((4, 8, 16, 32)), flow=UNetConfig((4, 8, 16, 32)),
                     pose=PoseConfig(widths=(4, 4, 8, 8, 8), head_width=8), num_scales=3)
DISP_LOGIT = -3.0                      # every disparity sigmoid(-3) = 0.0474
POSE = (0.0, 0.02, 0.0, 0.1, 0.0, -0.5)  # 0.02 rad about y, then 0.1 m right and 0.5 m forward
FLOWNET_OUT = (1.5, -0.25)
KS = {"a": np.array([[60.0, 0.0, 47.5], [0.0, 60.0, 31.5], [0.0, 0.0, 1.0]]),
      "b": np.array([[110.0, 0.0, 40.0], [0.0, 100.0, 35.0], [0.0, 0.0, 1.0]])}
REG = Registry({"flow": FLOW})


def constant_nets() -> JointNets:
    """Every DepthNet/PoseNet/FlowNet head outputs a constant: disparity sigmoid(DISP_LOGIT), pose POSE,
    flow FLOWNET_OUT (zero weights, set biases)."""
    nets = JointNets(CONFIG)
    with torch.no_grad():
        for head in nets.depth.heads:
            head.weight.zero_()
            head.bias.fill_(DISP_LOGIT)
        last = nets.pose.head[-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor(POSE) / 0.01)  # the PoseNet scales its head by 0.01
        for head in nets.flow.heads:
            head.weight.zero_()
            head.bias.copy_(torch.tensor(FLOWNET_OUT) / FlowNet.OUTPUT_SCALE)
    return nets


def expected_rigid(K: np.ndarray, backward: bool = False) -> np.ndarray:
    """By hand: depth from monodepth2's mapping of the constant disparity, T from POSE's rotation and
    translation (``backward``: the flow t -> t-1, T inverted: the PoseNet's POSE is the pair (t-1, t)'s);
    ``(H, W, 2)`` float64."""
    disp = 1.0 / (1.0 + np.exp(-DISP_LOGIT))
    depth = 1.0 / (1.0 / CONFIG.max_depth + (1.0 / CONFIG.min_depth - 1.0 / CONFIG.max_depth) * disp)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rot_y(POSE[1]), POSE[3:]
    T = np.linalg.inv(T) if backward else T
    flow = flow_from_depth_pose(torch.full((1, 1, H, W), depth, dtype=torch.float64), torch.from_numpy(T)[None],
                                torch.from_numpy(K)[None])
    return flow[0].permute(1, 2, 0).numpy()


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("flowrigid")
    (folder / "m.yaml").write_text(yaml.safe_dump({"cache_root": "cache"}))
    manifest = load_manifest(folder / "m.yaml", REG)
    shards = shard_entry(manifest.cache_root, KS, (W, H), textured=True)
    save_nets(folder / "train.pt", {n: getattr(constant_nets(), n) for n in ("depth", "pose", "flow")}, CONFIG)
    return folder, manifest, shards


def params(path: Path, **extra: object) -> dict:
    return {"source": "checkpoint", "checkpoint": str(path), "device": "cpu", **extra}


def test_rigid_flow_of_constant_depth_and_pose(site) -> None:
    folder, manifest, shards = site
    entry = build_entry(manifest, "flow", params(folder / "train.pt", rigid=True), {"shards": shards}, registry=REG)
    rigid, flow = (load_npz(entry.file(f"{name}/{PART}.npz")) for name in ("rigid", "flow"))
    assert sorted(rigid) == sorted(flow) == ["a", "b"]
    for key, K in KS.items():  # each sample's own K
        assert rigid[key].dtype == np.float16 and rigid[key].shape == (H, W, 2)
        np.testing.assert_allclose(rigid[key].astype(np.float64), expected_rigid(K), rtol=2e-3, atol=2e-3)
        np.testing.assert_allclose(flow[key].astype(np.float32), np.broadcast_to(FLOWNET_OUT, (H, W, 2)), atol=1e-3)
    assert np.abs(expected_rigid(KS["b"]) - expected_rigid(KS["a"])).max() > 1.0  # K matters
    assert json.loads(entry.file("summary.json").read_text())["rigid"] is True


def test_rigid_enters_the_key_only_when_set(site) -> None:
    folder, manifest, shards = site
    path = folder / "train.pt"
    plain = derived_node(manifest, REG, "flow", params(path), {"shards": shards})
    off = derived_node(manifest, REG, "flow", params(path, rigid=False), {"shards": shards})
    on = derived_node(manifest, REG, "flow", params(path, rigid=True), {"shards": shards})
    assert plain.key == off.key != on.key
    assert "rigid" not in plain.extra and "rigid" not in FLOW.keyed_params(off.params)


def test_rigid_needs_a_train_checkpoint(site) -> None:
    folder, manifest, shards = site
    save_flownet(folder / "flownet.pt", constant_nets().flow, CONFIG)
    with pytest.raises(UserError, match="a 'flownet' checkpoint holds no DepthNet and PoseNet"):
        build_entry(manifest, "flow", params(folder / "flownet.pt", rigid=True), {"shards": shards}, registry=REG)
    with pytest.raises(UserError, match="rigid: true needs a kind: train checkpoint"):
        derived_node(manifest, REG, "flow", {"source": "dis", "rigid": True}, {"shards": shards})
    with pytest.raises(UserError, match="not source: pretrain"):
        bad = {"source": "pretrain", "rigid": True, "checkpoint": str(folder / "train.pt")}
        derived_node(manifest, REG, "flow", bad, {"shards": shards})


def test_dis_with_rigid_keeps_the_dis_flow_and_adds_the_checkpoints_rigid_flow(site) -> None:
    folder, manifest, shards = site
    both = {"source": "dis", "rigid": True, "checkpoint": str(folder / "train.pt"), "device": "cpu"}
    entry = build_entry(manifest, "flow", both, {"shards": shards}, registry=REG)
    plain = build_entry(manifest, "flow", {"source": "dis"}, {"shards": shards}, registry=REG)
    assert entry.key != plain.key and "checkpoint_sha256" in entry.meta()["extra"]
    dis, flow, rigid = load_npz(plain.file(f"flow/{PART}.npz")), *(load_npz(entry.file(f"{n}/{PART}.npz"))
                                                                    for n in ("flow", "rigid"))
    assert sorted(dis) == sorted(flow) == sorted(rigid) == ["a", "b"]
    for key, K in KS.items():
        np.testing.assert_array_equal(flow[key], dis[key])  # DIS's flow, not the checkpoint's FlowNet
        assert np.abs(flow[key].astype(np.float32) - FLOWNET_OUT).max() > 0.1
        np.testing.assert_allclose(rigid[key].astype(np.float64), expected_rigid(K), rtol=2e-3, atol=2e-3)
    summary = json.loads(entry.file("summary.json").read_text())
    assert summary["rigid"] is True and summary["source"].startswith("dis")


def test_backward_adds_both_flows_to_frame_t_minus_1(site) -> None:
    folder, manifest, shards = site
    path = folder / "train.pt"
    entry = build_entry(manifest, "flow", params(path, rigid=True, backward=True), {"shards": shards}, registry=REG)
    rigid_only = derived_node(manifest, REG, "flow", params(path, rigid=True), {"shards": shards})
    assert entry.key != rigid_only.key and entry.meta()["extra"]["backward"] is True
    back, rigid_back = (load_npz(entry.file(f"{n}/{PART}.npz")) for n in ("back", "rigid_back"))
    for key, K in KS.items():
        np.testing.assert_allclose(rigid_back[key].astype(np.float64), expected_rigid(K, backward=True),
                                   rtol=2e-3, atol=2e-3)
        assert np.abs(expected_rigid(K, backward=True) + expected_rigid(K)).max() > 0.1  # not just -forward
        np.testing.assert_allclose(back[key].astype(np.float32), np.broadcast_to(FLOWNET_OUT, (H, W, 2)), atol=1e-3)
    assert json.loads(entry.file("summary.json").read_text())["backward"] is True
    # DIS: the flow t -> t-1 is DIS's on (t, t-1)
    dis = build_entry(manifest, "flow", {**params(path, rigid=True, backward=True), "source": "dis"},
                      {"shards": shards}, registry=REG)
    frames = {s["key"]: s for s in iter_part_frames(shards, PART)}
    for key, back in load_npz(dis.file(f"back/{PART}.npz")).items():
        np.testing.assert_array_equal(back, DisFlow()(frames[key]["cur"], frames[key]["prev"]).astype(np.float16))
    np.testing.assert_array_equal(load_npz(dis.file(f"rigid_back/{PART}.npz"))["a"], rigid_back["a"])


def test_backward_without_rigid_adds_the_flow_to_frame_t_minus_1_only(site) -> None:
    """DIS: back/ is DIS on (t, t-1), no rigid arrays, the forward flow unchanged; a FlowNet checkpoint:
    its flow of (t, t-1); keyed only when set."""
    folder, manifest, shards = site
    plain = build_entry(manifest, "flow", {"source": "dis"}, {"shards": shards}, registry=REG)
    back = build_entry(manifest, "flow", {"source": "dis", "backward": True}, {"shards": shards}, registry=REG)
    assert back.key != plain.key and back.meta()["extra"] == {"backward": True}
    assert "backward" not in plain.meta()["extra"]
    assert not back.file(f"rigid_back/{PART}.npz").exists() and not back.file(f"rigid/{PART}.npz").exists()
    frames = {s["key"]: s for s in iter_part_frames(shards, PART)}
    np.testing.assert_array_equal(load_npz(back.file(f"flow/{PART}.npz"))["a"], load_npz(plain.file(f"flow/{PART}.npz"))["a"])
    for key, flow in load_npz(back.file(f"back/{PART}.npz")).items():
        np.testing.assert_array_equal(flow, DisFlow()(frames[key]["cur"], frames[key]["prev"]).astype(np.float16))
        assert np.abs(flow.astype(np.float32) - DisFlow()(frames[key]["cur"], frames[key]["next"])).max() > 0.1
    path = folder / "train.pt"  # its FlowNet gives the flow
    net = build_entry(manifest, "flow", {"source": "checkpoint", "checkpoint": str(path), "backward": True,
                                         "device": "cpu"}, {"shards": shards}, registry=REG)
    for key, flow in load_npz(net.file(f"back/{PART}.npz")).items():
        np.testing.assert_allclose(flow.astype(np.float32), np.broadcast_to(FLOWNET_OUT, (H, W, 2)), atol=1e-3)
    assert sorted(load_npz(net.file(f"back/{PART}.npz"))) == ["a", "b"]
