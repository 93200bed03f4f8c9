"""Synthetic velodyne scans + KITTI calib text: projected back, they give the exact GT depth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jdof_pipe.data.kitti_png import read_depth_png
from jdof_pipe.stage import Context, PartWriter
from stages.synth import STAGE

DATE = "2000_01_01"
DRIVE = f"{DATE}/{DATE}_drive_0001_sync"


def _parse(path: Path) -> dict[str, np.ndarray]:
    """KITTI ``key: numbers`` lines, by hand (non-numeric values skipped)."""
    out = {}
    for line in path.read_text().splitlines():
        key, _, val = line.partition(":")
        try:
            out[key] = np.array([float(x) for x in val.split()])
        except ValueError:
            pass
    return out


@pytest.fixture(scope="module", params=[False, True], ids=["zero_based", "one_based"])
def world(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, bool]:
    root = tmp_path_factory.mktemp("velo")
    params = STAGE.defaults() | {"width": 200, "height": 64, "drives": 1, "frames_per_drive": 3,
                                 "flow2015_pairs": 0, "cityscapes_sequences": 0,
                                 "calib_one_based": request.param}
    ctx = Context(stage=STAGE, params=params, manifest=None, inputs={}, entry=None, seed=11)
    STAGE.run_part(ctx, "drive_0001", PartWriter(root, "drive_0001"))
    STAGE.finalize(ctx, PartWriter(root, "final"))
    return root, request.param


def test_calib_files_have_kitti_keys_and_a_real_rig(world: tuple[Path, bool]) -> None:
    root, _ = world
    c2c, v2c = _parse(root / DATE / "calib_cam_to_cam.txt"), _parse(root / DATE / "calib_velo_to_cam.txt")
    for c in range(4):
        for key, n in (("S", 2), ("K", 9), ("D", 5), ("R", 9), ("T", 3), ("S_rect", 2), ("R_rect", 9), ("P_rect", 12)):
            assert c2c[f"{key}_0{c}"].size == n, f"{key}_0{c}"
    assert c2c["S_rect_02"].tolist() == [200.0, 64.0]
    R = v2c["R"].reshape(3, 3)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-5)
    assert np.abs(R - np.eye(3)).max() > 0.5  # velodyne x forward -> camera z: not an identity
    np.testing.assert_allclose(R[2], [1, 0, 0], atol=0.05)
    p2 = c2c["P_rect_02"].reshape(3, 4)
    baseline = np.linalg.solve(p2[:, :3], p2[:, 3])
    assert 0.0 < np.linalg.norm(baseline) < 0.1  # small offset of camera 2 from rectified camera 0
    p3 = c2c["P_rect_03"].reshape(3, 4)
    assert np.linalg.solve(p3[:, :3], p3[:, 3])[0] < -0.4  # the right camera ~0.5 m to the right


def test_velodyne_points_project_to_their_pixels_with_gt_depth(world: tuple[Path, bool]) -> None:
    root, one_based = world
    c2c, v2c = _parse(root / DATE / "calib_cam_to_cam.txt"), _parse(root / DATE / "calib_velo_to_cam.txt")
    rt = np.eye(4)
    rt[:3, :3], rt[:3, 3] = v2c["R"].reshape(3, 3), v2c["T"]
    r_rect = np.eye(4)
    r_rect[:3, :3] = c2c["R_rect_00"].reshape(3, 3)
    P = c2c["P_rect_02"].reshape(3, 4) @ r_rect @ rt
    for frame in range(3):
        pts = np.fromfile(root / DRIVE / "velodyne_points/data" / f"{frame:010d}.bin", dtype="<f4").reshape(-1, 4)
        assert len(pts) > 500
        assert np.all(pts[:, 0] > 0) and np.all((pts[:, 3] >= 0) & (pts[:, 3] <= 1))
        h = np.concatenate([pts[:, :3].astype(np.float64), np.ones((len(pts), 1))], axis=1) @ P.T
        u, v, z = h[:, 0] / h[:, 2], h[:, 1] / h[:, 2], h[:, 2]
        off = 1.0 if one_based else 0.0
        col, row = np.round(u - off).astype(int), np.round(v - off).astype(int)
        np.testing.assert_allclose(u - off, col, atol=1e-3)  # exactly on a pixel centre
        np.testing.assert_allclose(v - off, row, atol=1e-3)
        gt = read_depth_png(root / DRIVE / "proj_depth/groundtruth/image_02" / f"{frame:010d}.png")
        assert np.all(gt[row, col] > 0)
        np.testing.assert_allclose(z, gt[row, col], atol=1.0 / 512 + 1e-4)
        rows = np.unique(row)
        assert 20 <= len(rows) <= 64  # scan lines, not a dense image
        # velodyne frame: z up -> points on the road are ~1.7 m below the sensor
        assert np.median(pts[:, 2][row > 50]) < -1.0


def test_generate_depth_map_reproduces_gt_depth(world: tuple[Path, bool]) -> None:
    kitti = pytest.importorskip("jdof_pipe.data.kitti")
    root, one_based = world
    frame = 1
    sparse = kitti.generate_depth_map(root / DATE, root / DRIVE / "velodyne_points/data" / f"{frame:010d}.bin")
    gt = read_depth_png(root / DRIVE / "proj_depth/groundtruth/image_02" / f"{frame:010d}.png")
    n_points = len(np.fromfile(root / DRIVE / "velodyne_points/data" / f"{frame:010d}.bin", dtype="<f4")) // 4
    if one_based:  # devkit convention: round(u) - 1 is the source pixel itself
        m = sparse > 0
        assert m.sum() == n_points
        np.testing.assert_allclose(sparse[m], gt[m], atol=1.0 / 512 + 1e-4)
    else:  # 0-based P: the devkit's -1 puts pixel (u, v)'s depth at (u - 1, v - 1); row/col 0 are lost
        m = sparse[:-1, :-1] > 0
        assert m.sum() > 0.9 * n_points
        np.testing.assert_allclose(sparse[:-1, :-1][m], gt[1:, 1:][m], atol=1.0 / 512 + 1e-4)
