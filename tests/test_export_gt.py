"""The export-gt stage: dense annotated GT read back exactly, velodyne (Eigen) GT that agrees with
the synthetic world's exact depth, moving-object masks from object ids, missing GT, real KITTI."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

from jdof_pipe.evaluation.gt_entry import with_image_paths

from tests.eval_world import run_stages, write_manifest
from jdof_pipe.data.kitti import generate_depth_map, read_depth_png
from jdof_pipe.errors import UserError
from jdof_pipe.npzio import load_npz

DRIVE = "2000_01_01/2000_01_01_drive_0002_sync"  # the test drive (test_drives: 1 of 2)
FRAMES = (1, 2, 3)  # frames 1..F-2 of a 5-frame drive


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict:
    tmp = tmp_path_factory.mktemp("gt")
    out = {}
    for protocol in ("benchmark", "eigen"):
        # calib_one_based: the devkit's round(u) - 1 then puts each velodyne point on its own pixel
        m = write_manifest(tmp / f"{protocol}.yaml", {"export-gt": {"params": {"protocol": protocol,
                                                                               "frames_per_part": 2}}},
                           synth={"calib_one_based": True})
        nodes = run_stages(m, ["export-gt"])
        out[protocol] = nodes["export-gt"].entry
        out["world"] = nodes["synth"].entry.path
    return out


def _all(entry) -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {}
    for part in entry.parts():
        arrays.update(load_npz(entry.file(f"gt/{part}.npz")))
    return arrays


def _key(frame: int) -> str:
    return f"{DRIVE.split('/')[1]}_{frame:010d}_l"


def test_benchmark_gt_is_the_annotated_png(exported: dict) -> None:
    entry, world = exported["benchmark"], exported["world"]
    assert entry.parts() == ["000000", "000001"]  # 3 frames, 2 per part
    gt = _all(entry)
    assert sorted(gt) == [_key(f) for f in FRAMES]
    for f in FRAMES:
        dense = read_depth_png(world / DRIVE / "proj_depth/groundtruth/image_02" / f"{f:010d}.png")
        assert gt[_key(f)].dtype == np.float32
        np.testing.assert_array_equal(gt[_key(f)], dense)
    index = pq.read_table(entry.file("index.parquet")).to_pylist()
    assert [r["key"] for r in index] == [_key(f) for f in FRAMES]
    assert [r["n_valid"] for r in index] == [int((gt[_key(f)] > 0).sum()) for f in FRAMES]
    # paths relative to the dataset root (the entry does not depend on where the cache lives)
    assert all(not Path(r["image"]).is_absolute() and (world / r["image"]).is_file()
               and r["image"].endswith(f"{r['frame']:010d}.png") for r in index)
    assert [Path(r["image"]) for r in with_image_paths(entry, index)] == [world / r["image"] for r in index]


def test_eigen_gt_is_velodyne_agreeing_with_exact_depth(exported: dict) -> None:
    eigen, dense = _all(exported["eigen"]), _all(exported["benchmark"])
    world = exported["world"]
    for f in FRAMES:
        v, d = eigen[_key(f)], dense[_key(f)]
        assert v.shape == d.shape == (48, 128)
        velo = world / DRIVE / "velodyne_points/data" / f"{f:010d}.bin"
        np.testing.assert_array_equal(v, generate_depth_map(world / "2000_01_01", velo, 2, vel_depth=True))
        both = (v > 0) & (d > 0)
        assert 500 < both.sum() < 0.8 * (d > 0).sum()  # sparse scan lines, not the dense map
        # vel_depth stores velodyne x, which is camera-2 z plus the rig's ~0.24 m lever arm: a wrong
        # frame, camera or calib would scatter the difference by metres
        diff = v[both] - d[both]
        offset = float(np.median(diff))
        assert 0.15 < offset < 0.35
        assert float(np.mean(np.abs(diff - offset) < 0.05)) > 0.9


def test_masks_are_the_moving_cars(exported: dict) -> None:
    entry, world = exported["benchmark"], exported["world"]
    masks: dict[str, np.ndarray] = {}
    for part in entry.parts():
        masks.update(load_npz(entry.file(f"masks/{part}.npz")))
    objects = json.loads((world / DRIVE / "gt/objects.json").read_text())
    moving = [o["id"] for o in objects if o["moving"]]
    parked = [o["id"] for o in objects if not o["moving"]]
    parked_px = 0
    for f in FRAMES:
        ids = cv2.imread(str(world / DRIVE / "gt/obj" / f"{f:010d}.png"), cv2.IMREAD_UNCHANGED)
        mask = masks[_key(f)].astype(bool)
        np.testing.assert_array_equal(mask, np.isin(ids, moving))
        assert mask.any()
        assert not mask[np.isin(ids, parked)].any()
        parked_px += int(np.isin(ids, parked).sum())
    assert parked_px > 0  # the check above had parked-car pixels to look at
    rows = pq.read_table(entry.file("index.parquet")).to_pylist()
    assert all(r["has_mask"] and r["n_dynamic"] > 0 for r in rows)


def _kitti_copy(tmp: Path, world: Path) -> Path:
    dst = tmp / "kitti"
    shutil.copytree(world, dst, ignore=shutil.ignore_patterns("parts", "meta.json", ".locks", ".staging"))
    return dst


def test_missing_velodyne_exits_or_is_skipped(tmp_path: Path, exported: dict) -> None:
    root = _kitti_copy(tmp_path, exported["world"])
    missing = root / DRIVE / "velodyne_points/data" / f"{2:010d}.bin"
    missing.unlink()
    ds = {"k": {"format": "kitti_raw", "root": str(root)}}
    top = {"splits": {"test": str(root / "splits/demo/test_files.txt")}}
    params = {"protocol": "eigen", "dataset": "k", "split": "test"}
    m = write_manifest(tmp_path / "err.yaml", {"export-gt": {"params": params}}, ds, **top)
    with pytest.raises(UserError, match=str(missing)):
        run_stages(m, ["export-gt"])
    m = write_manifest(tmp_path / "skip.yaml", {"export-gt": {"params": {**params, "on_missing": "skip"}}}, ds, **top)
    entry = run_stages(m, ["export-gt"])["export-gt"].entry
    summary = json.loads(entry.file("summary.json").read_text())
    assert summary["frames"] == 2 and [s["key"] for s in summary["skipped"]] == [_key(2)]
    assert sorted(_all(entry)) == [_key(1), _key(3)]


def test_protocol_needs_a_matching_dataset(tmp_path: Path) -> None:
    m = write_manifest(tmp_path / "m.yaml", {"export-gt": {"params": {"protocol": "depth_selection"}}})
    with pytest.raises(UserError, match="kitti_depth_selection"):
        run_stages(m, ["export-gt"])


def test_real_kitti_eigen_and_depth_selection(tmp_path: Path, real_data: Path) -> None:
    split = tmp_path / "eigen_sample.txt"
    split.write_text("2011_09_26/2011_09_26_drive_0013_sync 0000000000 l\n")
    ds = {"kitti": {"format": "kitti_raw", "root": str(real_data / "kitti_raw")},
          "sel": {"format": "kitti_depth_selection", "root": str(real_data / "kitti_depth_selection")}}
    m = write_manifest(tmp_path / "e.yaml", {"export-gt": {"params": {"protocol": "eigen", "dataset": "kitti",
                                                                     "split": "sample"}}}, ds,
                       splits={"sample": str(split)})
    (depth,) = _all(run_stages(m, ["export-gt"])["export-gt"].entry).values()
    assert depth.shape == (375, 1242)  # S_rect_02 of the 2011_09_26 calib
    valid = depth[depth > 0]
    assert 10_000 < valid.size < 0.2 * depth.size and valid.max() < 120
    m = write_manifest(tmp_path / "s.yaml", {"export-gt": {"params": {"protocol": "depth_selection",
                                                                     "dataset": "sel"}}}, ds)
    gt = _all(run_stages(m, ["export-gt"])["export-gt"].entry)
    assert list(gt) == ["2011_09_26_drive_0002_sync_0000000053_l"]
    png = (real_data / "kitti_depth_selection/val_selection_cropped/groundtruth_depth/"
           "2011_09_26_drive_0002_sync_groundtruth_depth_0000000053_image_02.png")
    np.testing.assert_array_equal(gt["2011_09_26_drive_0002_sync_0000000053_l"], read_depth_png(png))


def test_annotated_gt_from_a_kitti_depth_dataset(tmp_path: Path, exported: dict) -> None:
    root = _kitti_copy(tmp_path, exported["world"])
    annotated = tmp_path / "annotated"
    drive = DRIVE.split("/")[1]
    shutil.copytree(root / DRIVE / "proj_depth", annotated / "val" / drive / "proj_depth")  # data_depth_annotated
    shutil.rmtree(root / DRIVE / "proj_depth")  # so the raw root cannot be where it is read from
    ds = {"k": {"format": "kitti_raw", "root": str(root)}, "ann": {"format": "kitti_depth", "root": str(annotated)}}
    params = {"protocol": "annotated", "dataset": "k", "split": "test", "gt_dataset": "ann"}
    m = write_manifest(tmp_path / "a.yaml", {"export-gt": {"params": params}}, ds,
                       splits={"test": str(root / "splits/demo/test_files.txt")})
    gt = _all(run_stages(m, ["export-gt"])["export-gt"].entry)
    for f in FRAMES:
        png = annotated / "val" / drive / "proj_depth/groundtruth/image_02" / f"{f:010d}.png"
        np.testing.assert_array_equal(gt[_key(f)], read_depth_png(png))
