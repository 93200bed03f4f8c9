"""``segment_motion`` on real KITTI flow: DIS flow of raw drive 0013, frames 1 -> 2.

A black estate car overtakes on the right (it covers roughly x 830..1216, y 180..352 of the
1216 x 352 crop). Its flow points left, towards the focus of expansion, while the static scene on
the right streams to the right, so both modes must give it a dynamic region of its own.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from jdof_pipe.manifest import load_manifest
from jdof_pipe.npzio import load_npz
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.segmentation import region_stats, segment_motion
from jdof_pipe.segmentation.regions import IGNORE
from tests.scenes import assert_valid_labels

DRIVE = "kitti_raw/2011_09_26/2011_09_26_drive_0013_sync/image_02/data"
CAR_BODY = (slice(220, 300), slice(900, 1100))  # rows, columns surely on the car


def _crop(img: np.ndarray) -> np.ndarray:
    """375 x 1242 -> 352 x 1216: keep the bottom rows and the centre columns (KITTI's usual crop)."""
    h, w = img.shape[:2]
    x0 = (w - 1216) // 2
    return img[h - 352:, x0:x0 + 1216]


@pytest.fixture(scope="module")
def dis_flow(real_data: Path) -> np.ndarray:
    frames = []
    for name in ("0000000001.png", "0000000002.png"):
        path = real_data / DRIVE / name
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if img is None:
            pytest.skip(f"{path} is missing")
        frames.append(np.ascontiguousarray(_crop(img)))
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    return dis.calc(frames[0], frames[1], None)


@pytest.mark.parametrize("mode", ["paper", "residual"])
def test_overtaking_car_is_a_dynamic_region(dis_flow: np.ndarray, mode: str) -> None:
    labels = segment_motion(dis_flow, mode=mode)
    assert_valid_labels(labels, (352, 1216))
    body = labels[CAR_BODY]
    label = int(np.bincount(body.ravel()).argmax())
    assert label > 0 and (body == label).mean() > 0.95
    row = {r["region"]: r for r in region_stats(labels, dis_flow)}[label]
    assert row["x0"] >= 608 and row["area"] >= 20000  # on the right half, and most of the car
    assert row["mean_u"] < 0 < float(np.median(dis_flow[100:170, 700:1200, 0]))  # against the stream
    if mode == "residual":  # the static scene (trees, poles) leaves no residual: few regions
        assert labels.max() <= 3


def _kitti_sample_labels(folder: Path, backward: bool) -> tuple[dict[str, np.ndarray], dict]:
    """manifests/kitti-sample.yaml through the real stages (frames 1-3 at 1216x352, DIS medium, K from
    the shard), its flow params' ``backward`` set as given, the cache beside ``folder`` (the shard
    entry is shared): the segment entry's labels and summary."""
    root = Path(__file__).resolve().parents[1] / "manifests"
    body = yaml.safe_load((root / "kitti-sample.yaml").read_text())
    body["splits"] = {k: str(root / v) for k, v in body["splits"].items()}
    body["stages"]["flow"]["params"]["backward"] = backward
    body["cache_root"] = str(folder.parent / "cache")
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "m.yaml").write_text(yaml.safe_dump(body))
    reg = Registry.from_entry_points()
    man = load_manifest(folder / "m.yaml", reg)
    run(man, reg, ["segment"], workers=1, echo=lambda _: None)
    entry = resolve(man, reg)["segment"].entry
    labels = {k: v for f in sorted(entry.path.glob("labels/*.npz")) for k, v in load_npz(f).items()}
    return labels, json.loads(entry.file("summary.json").read_text())


def _left_regions(lab: np.ndarray) -> int:
    """Dynamic regions (labels 1..254) whose mean column is on the left half."""
    return sum(np.nonzero(lab == r)[1].mean() < 608 for r in np.unique(lab) if 0 < r < IGNORE)


def test_kitti_sample_keeps_the_car_and_drops_the_left_near_field(
        real_data: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # issue 18's KITTI check on the shipped manifest, segmenting as the demo's cold start does:
    # contact mode with the flow t -> t-1, the paper regions it drops in no region (label 255)
    monkeypatch.setenv("JDOF_REAL_DATA", str(real_data))
    labels, summary = _kitti_sample_labels(tmp_path / "back", backward=True)
    assert len(labels) == 3 and summary["mode"] == "contact"
    for key, lab in sorted(labels.items()):
        car = lab[CAR_BODY]
        assert ((car > 0) & (car != IGNORE)).mean() > 0.9, key      # the overtaking car, every frame
        assert _left_regions(lab) == 0, key                          # none on the static left half
    # the paper's regions on the static near field are in no region: not trained as moving, and
    # their flow (DIS's least reliable) not fitted either
    left = np.stack([lab[:, :608] for lab in labels.values()])
    assert (left == IGNORE).mean() > 0.2 and summary["ignored_fraction"] > 0.1   # 0.30 and 0.18
    # forward only (paper mode: 12 of 21 regions on the left half): the tree at the left border of
    # frame 3 leaves the view, DIS's flow to t+1 points towards the focus of expansion there and
    # reads as a point beyond the ground; t-1 still sees it, static (docs/EXPERIMENTS.md)
    forward, _ = _kitti_sample_labels(tmp_path / "fwd", backward=False)
    assert [_left_regions(forward[k]) for k in sorted(forward)] == [0, 0, 1]
    assert all(((forward[k][CAR_BODY] > 0) & (forward[k][CAR_BODY] != IGNORE)).mean() > 0.9 for k in forward)
