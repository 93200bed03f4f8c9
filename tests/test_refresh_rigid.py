"""Mask refresh in mode ``rigid`` on a tiny synthetic world: one export of all three nets, a flow entry
with the rigid flow of the current depth and pose, a rigid-mode segment entry with a quality block;
RNG-neutral, the nets' train/eval modes kept, and the default refresh unchanged."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import yaml

from jdof_pipe.checkpoint import load_checkpoint
from jdof_pipe.data.shard_entry import iter_part_frames
from jdof_pipe.errors import UserError
from jdof_pipe.flow.dis import DisFlow
from jdof_pipe.flow.rigid import RigidFlow
from jdof_pipe.manifest import load_manifest
from jdof_pipe.models import JointNets, ModelConfig
from jdof_pipe.npzio import load_npz
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.segmentation import segment_motion
from jdof_pipe.train.ddp import DistEnv
from jdof_pipe.train.refresh import export_path, refresh_masks
from tests.helpers import REG, UPSTREAM, quiet
from tests.helpers import STAGE_NETS as TINY

ENV = DistEnv(rank=0, world_size=1, local_rank=0, device=torch.device("cpu"))


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory):
    """The manifest and complete shard entry of a 96x32 world (2 drives, 4 triplets in 2 shards)."""
    folder = tmp_path_factory.mktemp("refresh-rigid")
    body = {"cache_root": "cache", "seed": 3, "datasets": {"synthetic": {"format": "synth"}},
            "stages": {k: UPSTREAM[k] for k in ("synth", "shard", "segment")}}
    (folder / "m.yaml").write_text(yaml.safe_dump(body))
    m = load_manifest(folder / "m.yaml", REG)
    run(m, REG, ["shard"], workers=1, echo=quiet)
    return folder, m, resolve(m, REG, ["shard"])["shard"].entry


def test_rigid_refresh_builds_the_rigid_flow_and_rigid_masks(world) -> None:
    folder, m, shards = world
    config = ModelConfig.from_dict(TINY)
    torch.manual_seed(0)
    nets = JointNets(config)
    nets.train()
    nets.pose.eval()
    rng, threads = torch.get_rng_state(), torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        flow, segment = refresh_masks(m, shards, nets.flow, config, 1, folder / "work", ENV, REG, mode="rigid",
                                      nets=nets)
        assert torch.get_num_threads() == 2  # the flow stage's nets ran here, and left the trainer's threads
    finally:
        torch.set_num_threads(threads)
    assert torch.equal(torch.get_rng_state(), rng)
    assert nets.depth.training and nets.flow.training and not nets.pose.training
    export = export_path(folder / "work", 1, "train")
    ck = load_checkpoint(export, kind="train")
    assert sorted(ck["models"]) == ["depth", "flow", "pose"]
    assert all(torch.equal(ck["models"]["pose"][k], v) for k, v in nets.pose.state_dict().items())
    assert flow.is_complete() and segment.is_complete()
    meta = flow.meta()
    assert meta["params"]["rigid"] is True and meta["params"]["checkpoint"] == str(export)
    assert meta["extra"]["rigid"] is True
    parts = list(flow.parts())
    assert len(parts) == 2
    by_hand = RigidFlow(export, "cpu").flow_many(iter_part_frames(shards, parts[0]))
    stored = load_npz(flow.file(f"rigid/{parts[0]}.npz"))
    assert sorted(stored) == sorted(by_hand)
    for key, r in by_hand.items():
        # float16 storage; the stage ran on the trainer's threads, the hand computation may not: 1 ulp
        np.testing.assert_allclose(stored[key].astype(np.float32), r, rtol=1e-3, atol=1e-3)
    assert segment.meta()["params"]["mode"] == "rigid" and segment.meta()["params"]["min_area"] == 0
    assert segment.meta()["inputs"]["flow"]["key"] == flow.key
    quality = json.loads(segment.file("summary.json").read_text())["quality"]
    assert quality is not None and quality["frames"] == 4  # the synthetic world's GT scores the masks


def test_default_refresh_still_exports_the_flownet_only(world) -> None:
    folder, m, shards = world
    config = ModelConfig.from_dict(TINY)
    torch.manual_seed(0)
    nets = JointNets(config)
    flow, segment = refresh_masks(m, shards, nets.flow, config, 2, folder / "work", ENV, REG)
    assert load_checkpoint(export_path(folder / "work", 2), kind="flownet")
    assert not flow.meta()["params"]["rigid"] and "rigid" not in flow.meta()["extra"]
    assert not any(flow.path.glob("rigid/*.npz")) and segment.meta()["params"]["mode"] == "paper"


def dis_refresh(world, seed: int, epoch: int, **kw: object):
    """A rigid refresh on DIS at ``epoch`` with fresh nets of torch seed ``seed``: (flow, segment)."""
    folder, m, shards = world
    config = ModelConfig.from_dict(TINY)
    torch.manual_seed(seed)
    nets = JointNets(config)
    return refresh_masks(m, shards, nets.flow, config, epoch, folder / "work", ENV, REG, mode="rigid", nets=nets,
                         flow="dis", **kw)


def test_rigid_refresh_on_dis_segments_dis_flow_against_the_nets_rigid_flow(world) -> None:
    folder, m, shards = world
    flow, segment = dis_refresh(world, 1, 3)
    dis = resolve(m, REG, ["flow"])["flow"].entry
    run(m, REG, ["flow"], workers=1, echo=quiet)  # the manifest's own DIS flow entry, built independently
    assert flow.meta()["params"]["source"] == "dis" and flow.key != dis.key
    for part in flow.parts():
        stored, initial = load_npz(flow.file(f"flow/{part}.npz")), load_npz(dis.file(f"flow/{part}.npz"))
        assert sorted(stored) == sorted(initial)
        assert all(np.array_equal(stored[k], initial[k]) for k in stored)
        by_hand = RigidFlow(export_path(folder / "work", 3, "train"), "cpu").flow_many(iter_part_frames(shards, part))
        rigid = load_npz(flow.file(f"rigid/{part}.npz"))
        for k, r in by_hand.items():
            np.testing.assert_allclose(rigid[k].astype(np.float32), r, rtol=1e-3, atol=1e-3)
    assert segment.meta()["params"]["mode"] == "rigid" and segment.meta()["inputs"]["flow"]["key"] == flow.key


def test_a_backward_refresh_adds_the_flows_to_t_minus_1_and_the_masks_use_them(world) -> None:
    folder, m, shards = world
    flow, segment = dis_refresh(world, 2, 5, backward=True)
    assert flow.meta()["params"]["backward"] is True and segment.meta()["inputs"]["flow"]["key"] == flow.key
    dis = DisFlow.from_params(m.stage_params.get("flow") or {})
    rigid = RigidFlow(export_path(folder / "work", 5, "train"), "cpu")
    params = segment.meta()["params"]
    for part in flow.parts():
        frames = list(iter_part_frames(shards, part))
        back, rigid_back, fwd, rig = (load_npz(flow.file(f"{n}/{part}.npz"))
                                      for n in ("back", "rigid_back", "flow", "rigid"))
        forward, by_hand = rigid.flow_many_both(frames)
        alone = rigid.flow_many(frames)  # the forward half of one DepthNet pass is the forward-only flow
        labels = load_npz(segment.file(f"labels/{part}.npz"))
        for s in frames:
            k = s["key"]
            np.testing.assert_array_equal(back[k], dis(s["cur"], s["prev"]).astype(np.float16))
            assert np.abs(back[k].astype(np.float32) - fwd[k].astype(np.float32)).max() > 0.5  # t-1, not t+1
            np.testing.assert_allclose(rigid_back[k].astype(np.float32), by_hand[k], rtol=1e-3, atol=1e-3)
            np.testing.assert_allclose(rig[k].astype(np.float32), forward[k], rtol=1e-3, atol=1e-3)
            np.testing.assert_array_equal(forward[k], alone[k])
            f32 = [a[k].astype(np.float32) for a in (fwd, rig, back, rigid_back)]
            np.testing.assert_array_equal(labels[k], segment_motion(
                f32[0], mode="rigid", min_area=params["min_area"], rigid=f32[1], rigid_px=params["rigid_px"],
                rigid_ratio=params["rigid_ratio"], flow_back=f32[2], rigid_back=f32[3]))
    config = ModelConfig.from_dict(TINY)
    with pytest.raises(UserError, match="backward flows need mode rigid"):
        refresh_masks(m, shards, JointNets(config).flow, config, 1, folder / "work", ENV, REG, backward=True)


def test_a_bad_mode_is_a_user_error(world) -> None:
    folder, m, shards = world
    config = ModelConfig.from_dict(TINY)
    nets = JointNets(config)
    with pytest.raises(UserError, match="mode must be one of"):
        refresh_masks(m, shards, nets.flow, config, 1, folder / "work", ENV, REG, mode="edges")
    with pytest.raises(ValueError, match="needs the nets"):
        refresh_masks(m, shards, nets.flow, config, 1, folder / "work", ENV, REG, mode="rigid")
    with pytest.raises(UserError, match="dis needs mode rigid"):
        refresh_masks(m, shards, nets.flow, config, 1, folder / "work", ENV, REG, flow="dis")
    with pytest.raises(UserError, match="flow must be one of"):
        refresh_masks(m, shards, nets.flow, config, 1, folder / "work", ENV, REG, mode="rigid", nets=nets, flow="raft")


def test_a_part_built_in_this_process_leaves_torch_threads_as_they_were(monkeypatch) -> None:
    """The builder's in-process path restores torch's thread count after each part, whatever the
    stage's part set (what a pool worker's one-thread setting must not do to a trainer)."""
    from types import SimpleNamespace

    import jdof_pipe.build as build

    def one_thread_part(ctx, part, wait=False):
        torch.set_num_threads(1)
        return "built"

    monkeypatch.setattr(build, "build_part", one_thread_part)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        ctx = SimpleNamespace(stage=SimpleNamespace(name="toy"))
        assert build.build_parts(ctx, ["p0", "p1"], workers=1, pooled=True) == {"p0": "built", "p1": "built"}
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(threads)
