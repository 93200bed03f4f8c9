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


def test_contact_mode_on_drive_0013_keeps_the_car_and_drops_the_left_near_field(
        real_data: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # issue 18's KITTI check through the real stages: manifests/kitti-sample.yaml (frames 1-3 at
    # 1216x352, DIS medium, K from the shard) with the segment stage in contact mode
    root = Path(__file__).resolve().parents[1] / "manifests"
    body = yaml.safe_load((root / "kitti-sample.yaml").read_text())
    body["splits"] = {k: str(root / v) for k, v in body["splits"].items()}
    body["stages"]["segment"]["params"]["mode"] = "contact"
    body["cache_root"] = str(tmp_path / "cache")
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(body))
    monkeypatch.setenv("JDOF_REAL_DATA", str(real_data))
    reg = Registry.from_entry_points()
    man = load_manifest(tmp_path / "m.yaml", reg)
    run(man, reg, ["segment"], workers=1, echo=lambda _: None)
    entry = resolve(man, reg)["segment"].entry
    labels = {k: v for f in sorted(entry.path.glob("labels/*.npz")) for k, v in load_npz(f).items()}
    assert len(labels) == 3 and json.loads(entry.file("summary.json").read_text())["mode"] == "contact"
    left = 0
    for key, lab in sorted(labels.items()):
        body_px = lab[CAR_BODY]
        assert (body_px > 0).mean() > 0.9, key                       # the overtaking car, every frame
        left += sum(np.nonzero(lab == r)[1].mean() < 608 for r in range(1, int(lab.max()) + 1))
    # paper mode: 12 of 21 regions on the left half; contact: 1 (the tree at the left border in
    # frame 3, whose DIS flow points towards the focus of expansion; docs/EXPERIMENTS.md)
    assert left <= 1
