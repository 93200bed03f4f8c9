"""The synth stage: byte-identical worlds per seed, KITTI/Flow 2015/Cityscapes layouts, params."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from jdof_pipe.data.kitti_png import read_depth_png, read_flow_png
from jdof_pipe.errors import UserError
from jdof_pipe.stage import Context, PartWriter
from stages.synth import STAGE

DATE = "2000_01_01"
TINY = {"width": 96, "height": 32, "drives": 2, "frames_per_drive": 4, "flow2015_pairs": 2,
        "cityscapes_sequences": 1, "cityscapes_frames": 3, "cityscapes_width": 64, "cityscapes_height": 32,
        "stereo": True}


def build(root: Path, seed: int, **params) -> dict[str, str]:
    """Run every part and finalize into ``root``; returns ``{relative path: sha256}``."""
    p = STAGE.defaults() | TINY | params
    STAGE.validate(p, None)
    ctx = Context(stage=STAGE, params=p, manifest=None, inputs={}, entry=None, seed=seed)
    for part in STAGE.parts(ctx):
        STAGE.run_part(ctx, part, PartWriter(root, part))
    STAGE.finalize(ctx, PartWriter(root, "final"))
    return {f.relative_to(root).as_posix(): hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted(root.rglob("*")) if f.is_file()}


@pytest.fixture(scope="module")
def worlds(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, dict, dict]:
    a, b, c = (tmp_path_factory.mktemp(n) for n in "abc")
    return a, build(a, 5), build(b, 5), build(c, 6)


def test_same_seed_byte_identical_other_seed_differs(worlds) -> None:
    _, first, again, other = worlds
    assert first == again
    assert set(first) == set(other)
    images = [k for k in first if "/image_0" in k and "/data/" in k]
    assert images and all(first[k] != other[k] for k in images)


def test_parts_are_independent_of_each_other(tmp_path: Path, worlds) -> None:
    _, first, _, _ = worlds
    p = STAGE.defaults() | TINY
    ctx = Context(stage=STAGE, params=p, manifest=None, inputs={}, entry=None, seed=5)
    STAGE.run_part(ctx, "drive_0002", PartWriter(tmp_path, "drive_0002"))  # alone, without drive 1
    for f in tmp_path.rglob("*"):
        if f.is_file():
            assert hashlib.sha256(f.read_bytes()).hexdigest() == first[f.relative_to(tmp_path).as_posix()]


def test_kitti_raw_layout_and_gt_files(worlds) -> None:
    root, files, _, _ = worlds
    drive = root / DATE / f"{DATE}_drive_0001_sync"
    for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"):
        assert (root / DATE / name).is_file()
    for i in range(4):
        img = cv2.imread(str(drive / "image_02/data" / f"{i:010d}.png"), cv2.IMREAD_UNCHANGED)
        assert img.shape == (32, 96, 3) and img.dtype == np.uint8
        assert (drive / "image_03/data" / f"{i:010d}.png").is_file()
        obj = cv2.imread(str(drive / "gt/obj" / f"{i:010d}.png"), cv2.IMREAD_UNCHANGED)
        assert obj.dtype == np.uint16 and obj.shape == (32, 96)
        assert read_depth_png(drive / "proj_depth/groundtruth/image_02" / f"{i:010d}.png").max() > 5.0
    assert not (drive / "gt/flow" / f"{3:010d}.png").exists()  # the last frame has no t+1
    objects = json.loads((drive / "gt/objects.json").read_text())
    assert {o["kind"] for o in objects} >= {"parked", "oncoming", "lead"}
    assert all(o["moving"] == (o["kind"] != "parked") for o in objects)
    poses = np.load(drive / "gt/object_poses.npy", allow_pickle=False)
    assert poses.shape == (4, len(objects), 4, 4)
    stamps = (drive / "image_02/timestamps.txt").read_text().splitlines()
    assert len(stamps) == 4 and stamps[1].startswith("2000-01-01 12:00:00.1")


def test_poses_and_depth_files_reproduce_static_flow_files(worlds) -> None:
    root, _, _, _ = worlds
    drive = root / DATE / f"{DATE}_drive_0002_sync"
    c2w = np.loadtxt(drive / "gt/cam_to_world.txt").reshape(-1, 3, 4)
    T = np.loadtxt(drive / "gt/poses.txt").reshape(-1, 3, 4)
    P = np.concatenate([c2w, np.broadcast_to([[[0, 0, 0, 1.0]]], (len(c2w), 1, 4))], axis=1)
    np.testing.assert_allclose(T, (np.linalg.inv(P[1:]) @ P[:-1])[:, :3], atol=1e-9)
    p2 = np.array([float(x) for x in (root / DATE / "calib_cam_to_cam.txt").read_text()
                   .split("P_rect_02:")[1].splitlines()[0].split()]).reshape(3, 4)
    K = p2[:, :3]
    for i in range(3):
        depth = read_depth_png(drive / "proj_depth/groundtruth/image_02" / f"{i:010d}.png")
        flow, valid = read_flow_png(drive / "gt/flow" / f"{i:010d}.png")
        obj = cv2.imread(str(drive / "gt/obj" / f"{i:010d}.png"), cv2.IMREAD_UNCHANGED)
        v, u = np.mgrid[0:32, 0:96].astype(np.float64)
        X = np.stack([(u - K[0, 2]) / K[0, 0] * depth, (v - K[1, 2]) / K[1, 1] * depth, depth], -1)
        Y = X @ T[i, :, :3].T + T[i, :, 3]
        fu = K[0, 0] * Y[..., 0] / Y[..., 2] + K[0, 2] - u
        fv = K[1, 1] * Y[..., 1] / Y[..., 2] + K[1, 2] - v
        m = valid & (obj == 0) & (depth > 0) & (depth < 60)
        assert m.sum() > 500
        err = np.hypot(fu - flow[..., 0], fv - flow[..., 1])[m]
        assert err.max() < 0.05  # png quantisation only (1/64 px flow, 1/256 m depth)


def test_splits_are_monodepth2_format_over_interior_frames(worlds) -> None:
    root, _, _, _ = worlds
    train = (root / "splits/demo/train_files.txt").read_text().splitlines()
    test = (root / "splits/demo/test_files.txt").read_text().splitlines()
    assert train == [f"{DATE}/{DATE}_drive_0001_sync {i} {s}" for i in (1, 2) for s in "lr"]
    assert test == [f"{DATE}/{DATE}_drive_0002_sync {i} l" for i in (1, 2)]
    assert (root / "splits/demo/val_files.txt").read_text().splitlines() == test
    meta = json.loads((root / "synth.json").read_text())
    assert meta["drives"] == [f"{DATE}/{DATE}_drive_000{n}_sync" for n in (1, 2)]


def test_flow2015_layout(worlds) -> None:
    base = worlds[0] / "flow2015/training"
    for i in range(2):
        a = cv2.imread(str(base / "image_2" / f"{i:06d}_10.png"))
        assert a.shape == (32, 96, 3) and (base / "image_2" / f"{i:06d}_11.png").is_file()
        occ_flow, occ = read_flow_png(base / "flow_occ" / f"{i:06d}_10.png")
        noc_flow, noc = read_flow_png(base / "flow_noc" / f"{i:06d}_10.png")
        assert noc.sum() > 0 and np.all(occ[noc]) and occ.sum() >= noc.sum()
        np.testing.assert_array_equal(occ_flow[noc], noc_flow[noc])
        obj = cv2.imread(str(base / "obj_map" / f"{i:06d}_10.png"), cv2.IMREAD_UNCHANGED)
        assert obj.dtype == np.uint8 and obj.shape == (32, 96)
        assert (base / "calib_cam_to_cam" / f"{i:06d}.txt").read_text().count("P_rect_0") == 4


def test_cityscapes_layout_and_intrinsics(worlds) -> None:
    base = worlds[0] / "cityscapes"
    for f in range(3):
        stem = f"synthville_000000_{f:06d}"
        img = cv2.imread(str(base / "leftImg8bit_sequence/train/synthville" / f"{stem}_leftImg8bit.png"))
        assert img.shape == (32, 64, 3)
        cam = json.loads((base / "camera/train/synthville" / f"{stem}_camera.json").read_text())
        # intrinsics of the full 2048x1024 frame, as in real Cityscapes files
        assert cam["intrinsic"]["fx"] == pytest.approx(2262.52) and cam["intrinsic"]["u0"] == pytest.approx(1096.98)
        assert set(cam["extrinsic"]) >= {"baseline", "pitch", "z"}


@pytest.mark.parametrize("bad, match", [({"ego_speed": [5.0]}, "ego_speed"), ({"car_speed": [9.0, 3.0]}, "car_speed"),
                                        ({"date": "2000-01-01"}, "date"), ({"split": "../x"}, "split"),
                                        ({"test_drives": 3}, "test_drives"), ({"intrinsics": [1, 2, 3]}, "intrinsics"),
                                        ({"max_curvature": 0.2}, "max_curvature")])
def test_bad_params_are_user_errors_naming_the_key(bad: dict, match: str) -> None:
    with pytest.raises(UserError, match=match):
        STAGE.validate(STAGE.defaults() | TINY | bad, None)


def test_noise_param_changes_frames_only(tmp_path: Path, worlds) -> None:
    _, clean, _, _ = worlds
    noisy = build(tmp_path, 5, noise=2.0, flow2015_pairs=0, cityscapes_sequences=0)
    for k, digest in noisy.items():
        if "/image_0" in k and "/data/" in k:
            assert digest != clean[k]
        elif "/gt/" in k or "proj_depth" in k:
            assert digest == clean[k]
