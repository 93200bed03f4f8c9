"""The segment stage on hand-made shard and flow entries: each sample's own K reaches
``segment_motion``, frame t+1's labels are written, data without GT get no quality block, and
rigid mode reads the flow entry's rigid flows (or says it has none)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from jdof_pipe.cache.entry import Entry
from jdof_pipe.data.shard_entry import intrinsics_at, part_intrinsics
from jdof_pipe.errors import UserError
from jdof_pipe.geometry import flow_from_depth_pose
from jdof_pipe.npzio import load_npz
from jdof_pipe.segmentation import segment_motion
from jdof_pipe.segmentation.warp_labels import warp_labels
from tests.scenes import rot_y
from tests.toy_entries import PART, flow_entry, run_segment, shard_entry

H, W = 128, 416
# a long lens (f = 1.2 W; the guess is 0.58 W) on a camera turning 0.05 rad per frame: the
# rotation's flow is K R K^-1, so only the true focal length explains the static scene
K_LONG = np.array([[1.2 * W, 0.0, W / 2], [0.0, 1.2 * W, H / 2], [0.0, 0.0, 1.0]])
CAR = (2.0, 4.0, 0.15, 1.65, 8.0)  # x0, x1, y0, y1 (m, camera t), depth z: a car in the right lane
CAR_MOVE = (0.0, 0.0, 1.5)         # its own motion t -> t+1: forward, faster than us


def street(K: np.ndarray, yaw: float = 0.05,
           move: tuple[float, float, float] = CAR_MOVE) -> tuple[np.ndarray, np.ndarray]:
    """Exact flow ``(H, W, 2)`` of a road between facades with the car, and the car's mask ``(H, W)``:
    camera forward 1 m and turning ``yaw``; the car's points move by ``move`` first (zeros: the
    rigid flow of the scene's depth and the camera's pose)."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    dx, dy = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.minimum.reduce([np.where(dy > 0, 1.65 / dy, np.inf), np.where(dx > 0, 8.0 / dx, np.inf),
                               np.where(dx < 0, -8.0 / dx, np.inf), np.full_like(dx, 300.0)])
    x0, x1, y0, y1, zc = CAR
    car = (dx * zc >= x0) & (dx * zc <= x1) & (dy * zc >= y0) & (dy * zc <= y1)
    z = np.where(car, zc, z)
    T = np.eye(4)
    T[:3, :3], T[2, 3] = rot_y(yaw), -1.0
    own = np.eye(4)
    own[:3, 3] = move

    def flow(pose: np.ndarray) -> np.ndarray:
        f = flow_from_depth_pose(torch.from_numpy(z)[None, None], torch.from_numpy(pose)[None],
                                 torch.from_numpy(K)[None])
        return f[0].permute(1, 2, 0).numpy()

    return np.where(car[..., None], flow(T @ own), flow(T)).astype(np.float32), car


@pytest.fixture(scope="module")
def entries(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Entry, np.ndarray, np.ndarray]:
    folder = tmp_path_factory.mktemp("segstage")
    flow, car = street(K_LONG)
    shards = shard_entry(folder / "cache", {"long": K_LONG}, (W, H))
    return folder, flow_entry(folder / "cache", shards, {PART: {"long": flow}}), flow, car


def test_the_scene_needs_the_true_intrinsics() -> None:
    flow, car = street(K_LONG)
    right = segment_motion(flow, mode="residual", K=K_LONG)
    assert right.max() == 1 and (right[~car] == 0).all()  # one region, nothing static in it
    assert (right[car] == 1).sum() >= car.sum() - 4  # the car, but for the majority vote's corners
    guessed = segment_motion(flow, mode="residual")  # f = 0.58 W: the turn leaves a residual
    assert (guessed[~car] > 0).mean() > 0.2


def test_shard_samples_give_their_own_K(entries) -> None:
    _, flow, _, _ = entries
    shards = Entry(flow.root, "shard", "toyshard")
    (K, meta), = part_intrinsics(shards, PART).values()
    np.testing.assert_allclose(K, K_LONG, rtol=1e-6)
    assert meta["drive"] == "toy"
    # a flow at half the frame's resolution gets K at that resolution (pixel-centre convention)
    half = intrinsics_at(K, (W, H), (H // 2, W // 2, 2))
    np.testing.assert_allclose(half[[0, 0, 1, 1], [0, 2, 1, 2]], [0.6 * W, W / 4 - 0.25, 0.6 * W, H / 4 - 0.25])


@pytest.mark.parametrize("mode", ["residual", "hybrid"])
def test_segment_stage_uses_the_samples_K(entries, mode: str) -> None:
    folder, flow_e, flow, car = entries
    seg = run_segment(folder, flow_e, mode=mode, min_area=3000)
    labels = load_npz(seg.file(f"labels/{PART}.npz"))["long"]
    expected = segment_motion(flow_e_flow(flow_e), mode=mode, min_area=3000, K=K_LONG)
    np.testing.assert_array_equal(labels, expected)
    # the car is a dynamic region on its own and the static scene stays label 0
    assert labels.max() == 1 and (labels[~car] == 0).all()
    assert (labels[car] == 1).sum() >= car.sum() - 4


def flow_e_flow(flow_e: Entry) -> np.ndarray:
    """The flow as the stage reads it (float16 in the entry)."""
    return load_npz(flow_e.file(f"flow/{PART}.npz"))["long"].astype(np.float32)


def test_segment_stage_writes_frame_t1_labels(entries) -> None:
    folder, flow_e, _, car = entries
    seg = run_segment(folder, flow_e, mode="residual", min_area=3000)
    labels = load_npz(seg.file(f"labels/{PART}.npz"))["long"]
    labels_t1 = load_npz(seg.file(f"labels_t1/{PART}.npz"))["long"]
    assert labels_t1.dtype == np.uint8 and labels_t1.shape == labels.shape
    np.testing.assert_array_equal(labels_t1, warp_labels(labels, flow_e_flow(flow_e)))
    assert labels_t1.sum() > 0 and not np.array_equal(labels_t1, labels)  # the car moved


def test_data_without_ground_truth_have_no_quality_block(entries) -> None:
    folder, flow_e, _, _ = entries
    seg = run_segment(folder, flow_e, mode="paper", min_area=3000)
    summary = json.loads(seg.file("summary.json").read_text())
    assert summary["quality"] is None
    assert "not the synthetic world" in summary["quality_reason"] and "kitti_raw" in summary["quality_reason"]
    assert summary["samples"] == 1


def test_rigid_mode_segments_what_disagrees_with_the_rigid_flow(entries) -> None:
    folder, flow_e, flow, car = entries
    rigid, _ = street(K_LONG, move=(0.0, 0.0, 0.0))
    shards = Entry(flow_e.root, "shard", "toyshard")
    with_rigid = flow_entry(flow_e.root, shards, {PART: {"long": flow}}, key="toyrigid", rigids={PART: {"long": rigid}})
    seg = run_segment(folder, with_rigid, mode="rigid", min_area=3000)
    labels = load_npz(seg.file(f"labels/{PART}.npz"))["long"]
    stored = load_npz(with_rigid.file(f"rigid/{PART}.npz"))["long"].astype(np.float32)
    np.testing.assert_array_equal(labels, segment_motion(flow_e_flow(with_rigid), mode="rigid", min_area=3000,
                                                         rigid=stored))
    assert labels.max() == 1 and (labels[~car] == 0).all()
    assert (labels[car] == 1).sum() >= car.sum() - 12  # the majority vote rounds the corners
    assert json.loads(seg.file("summary.json").read_text())["mode"] == "rigid"
    # the rigid params enter the key in rigid mode only
    assert run_segment(folder, with_rigid, mode="rigid", min_area=3000, rigid_ratio=0.5).key != seg.key
    paper = run_segment(folder, flow_e, mode="paper", min_area=3000)
    assert run_segment(folder, flow_e, mode="paper", min_area=3000, rigid_ratio=0.5).key == paper.key


def test_rigid_mode_on_a_flow_entry_without_rigid_flows_says_so(entries) -> None:
    folder, flow_e, _, _ = entries
    with pytest.raises(UserError, match="segment mode rigid needs the flow entry's rigid flows") as err:
        run_segment(folder, flow_e, mode="rigid", min_area=3000)
    assert "\n" not in str(err.value) and "rigid: true" in str(err.value)


def test_only_contact_and_rigid_mode_add_to_the_key() -> None:
    """Paper-mode entries keep their keys; contact and rigid entries got new ones when those modes
    changed what they make of the flows t -> t-1 (the same flow entry may now give other labels);
    rigid mode keys its thresholds."""
    from stages.segment import PARAMS, _key_extra

    base = {k: p.default for k, p in PARAMS.items()}
    assert _key_extra({**base, "mode": "paper"}, None) == {}
    assert _key_extra({**base, "mode": "residual"}, None) == {}
    assert _key_extra({**base, "mode": "contact"}, None) == {"contact_version": 2}
    assert _key_extra({**base, "mode": "contact", "unconfirmed": "ignore"}, None) == {
        "contact_version": 2, "unconfirmed": "ignore"}
    assert _key_extra({**base, "mode": "paper", "unconfirmed": "ignore"}, None) == {}
    assert _key_extra({**base, "mode": "rigid", "rigid_px": 26.4}, None) == {
        "rigid_px": 26.4, "rigid_ratio": base["rigid_ratio"], "rigid_version": 2}


def test_unconfirmed_ignore_through_the_stage(tmp_path: Path) -> None:
    """Contact mode with ``unconfirmed: ignore``: the static sign the paper outlines is label 255,
    has no row in regions.parquet, and summary.json gives its share; other modes ignore the param."""
    import pyarrow.parquet as pq

    from jdof_pipe.segmentation.regions import IGNORE
    from tests.scenes import Box, make_scene

    s = make_scene(h=H, w=W, boxes=(Box(-3.5, -1.5, 0.15, 1.65, 14.0, move=(0.0, 0.0, -1.0)),
                                    Box(-1.2, 1.2, -1.5, -0.3, 7.0)), cam_h=1.65)  # oncoming car, sign
    shards = shard_entry(tmp_path / "cache", {"sign": s.K}, (W, H))
    flow_e = flow_entry(tmp_path / "cache", shards, {PART: {"sign": s.flow}})
    seg = run_segment(tmp_path, flow_e, mode="contact", unconfirmed="ignore")
    labels = load_npz(seg.file(f"labels/{PART}.npz"))["sign"]
    stored = load_npz(flow_e.file(f"flow/{PART}.npz"))["sign"].astype(np.float32)
    np.testing.assert_array_equal(labels, segment_motion(stored, mode="contact", K=s.K, unconfirmed="ignore"))
    assert (labels[s.masks[1]] == IGNORE).mean() > 0.9
    summary = json.loads(seg.file("summary.json").read_text())
    assert summary["ignored_fraction"] == pytest.approx((labels == IGNORE).mean())
    assert summary["ignored_fraction"] > 0.01 and summary["regions"] == 2  # primary + the car
    assert IGNORE not in pq.read_table(seg.file("regions.parquet")).column("region").to_pylist()
    static = run_segment(tmp_path, flow_e, mode="contact")
    assert static.key != seg.key
    assert json.loads(static.file("summary.json").read_text())["ignored_fraction"] == 0.0
    paper = run_segment(tmp_path, flow_e, mode="paper")
    assert run_segment(tmp_path, flow_e, mode="paper", unconfirmed="ignore").key == paper.key
