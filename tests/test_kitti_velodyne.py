"""generate_depth_map: an analytic calib + scan with hand-computed pixels, and the real drive 0013 scan."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jdof_pipe.data.kitti import generate_depth_map, load_velodyne_points
from jdof_pipe.errors import UserError


def _line(key: str, values: list[float]) -> str:
    return f"{key}: " + " ".join(f"{v:e}" for v in values) + "\n"


def _write_calib(d: Path) -> None:
    """velodyne (x fwd, y left, z up) -> camera (-y + 0.2, -z, x - 1); R_rect_00 = I;
    P_rect_02 = K [I | (0.5, 0, 0.25)] with f = 10, c = (10, 5), a 20x10 image; P_rect_00 = K [I | 0], 30x12.
    So a velodyne point lands at u = 10 (X + 0.5) / w + 10, v = 10 Y / w + 5 with camera-0 (X, Y, Z)
    = (0.2 - y, -z, x - 1) and camera-2 depth w = Z + 0.25."""
    (d / "calib_velo_to_cam.txt").write_text(
        "calib_time: 15-Mar-2012 11:37:16\n" + _line("R", [0, -1, 0, 0, 0, -1, 1, 0, 0])
        + _line("T", [0.2, 0, -1]) + _line("delta_f", [0, 0]) + _line("delta_c", [0, 0]))
    (d / "calib_cam_to_cam.txt").write_text(
        "calib_time: 09-Jan-2012 13:57:47\n" + _line("R_rect_00", [1, 0, 0, 0, 1, 0, 0, 0, 1])
        + _line("S_rect_00", [30, 12]) + _line("P_rect_00", [10, 0, 10, 0, 0, 10, 5, 0, 0, 0, 1, 0])
        + _line("S_rect_02", [20, 10]) + _line("P_rect_02", [10, 0, 10, 7.5, 0, 10, 5, 1.25, 0, 0, 1, 0.25]))


def _write_bin(path: Path, xyz: list[tuple[float, float, float]]) -> None:
    pts = np.zeros((len(xyz), 4), dtype="<f4")
    pts[:, :3] = xyz
    pts[:, 3] = 0.5
    pts.tofile(path)


# (velodyne xyz, camera-2 pixel (row, col), camera-2 depth), worked out by hand from _write_calib:
A = ((10.75, -0.5, 1.3), (3, 10), 10.0)      # u = 11.2, v = 3.7
B = ((20.75, -1.7, 2.6), (3, 10), 20.0)      # same ray as A, farther: A wins
D = ((5.75, 3.15, -1.05), (6, 4), 5.0)       # u = 5.1, v = 7.1
C = ((-1.25, -0.28, 0.42), (6, 4), -2.0)     # x < 0, projects onto D's pixel: must be dropped
EDGE_IN = ((10.75, -9.7, -0.1), (4, 19), 10.0)   # u = 20.4 -> column 19
EDGE_OUT = [(10.75, 10.3, -0.1), (10.75, -9.9, -0.1)]  # u = 0.4 -> -1, u = 20.6 -> 20: outside


def test_analytic_scan_lands_on_hand_computed_pixels(tmp_path: Path) -> None:
    _write_calib(tmp_path)
    _write_bin(tmp_path / "scan.bin", [B[0], A[0], C[0], D[0], EDGE_IN[0], *EDGE_OUT])
    depth = generate_depth_map(tmp_path, tmp_path / "scan.bin", cam=2)
    assert depth.shape == (10, 20) and depth.dtype == np.float32
    expected = np.zeros((10, 20))
    for _, (r, c), z in (A, D, EDGE_IN):
        expected[r, c] = z
    np.testing.assert_allclose(depth, expected, atol=1e-5)

    vel = generate_depth_map(tmp_path, tmp_path / "scan.bin", cam=2, vel_depth=True)
    expected[A[1]], expected[D[1]], expected[EDGE_IN[1]] = A[0][0], D[0][0], EDGE_IN[0][0]
    np.testing.assert_allclose(vel, expected, atol=1e-5)


def test_camera_0_uses_its_own_projection_and_size(tmp_path: Path) -> None:
    _write_calib(tmp_path)
    _write_bin(tmp_path / "scan.bin", [A[0]])
    depth = generate_depth_map(tmp_path, tmp_path / "scan.bin", cam=0)
    assert depth.shape == (12, 30)
    # camera 0: (0.7, -1.3, 9.75) -> u = 10.718, v = 3.667
    assert np.count_nonzero(depth) == 1 and depth[3, 10] == pytest.approx(9.75, abs=1e-5)


def test_point_behind_camera_with_nonnegative_x_is_zeroed(tmp_path: Path) -> None:
    _write_calib(tmp_path)
    # x = 0.5 >= 0 is kept, but camera depth is 0.5 - 1 + 0.25 = -0.25: u = 15.1, v = 8.1
    _write_bin(tmp_path / "scan.bin", [(0.5, 0.8275, 0.0775), D[0]])
    depth = generate_depth_map(tmp_path, tmp_path / "scan.bin")
    assert np.count_nonzero(depth) == 1 and depth[D[1]] == pytest.approx(5.0, abs=1e-5)


def test_bad_scan_size_is_user_error_naming_file(tmp_path: Path) -> None:
    _write_calib(tmp_path)
    (tmp_path / "torn.bin").write_bytes(b"\0" * 40)
    with pytest.raises(UserError, match=r"torn\.bin.*40 bytes"):
        generate_depth_map(tmp_path, tmp_path / "torn.bin")
    with pytest.raises(UserError, match=r"nothing\.bin"):
        load_velodyne_points(tmp_path / "nothing.bin")


def _calib_by_hand(path: Path) -> dict[str, np.ndarray]:
    out = {}
    for line in path.read_text().splitlines():
        key, _, value = line.partition(":")
        try:
            out[key] = np.array(value.split(), dtype=np.float64)
        except ValueError:
            pass
    return out


def test_real_drive_0013_frame_0(real_data: Path) -> None:
    date = real_data / "kitti_raw/2011_09_26"
    scan = date / "2011_09_26_drive_0013_sync/velodyne_points/data/0000000000.bin"
    depth = generate_depth_map(date, scan, cam=2)
    assert depth.shape == (375, 1242)
    z = depth[depth > 0]
    assert 5_000 < z.size < 40_000
    assert 1.0 < z.min() and z.max() < 85.0 and 8.0 < np.median(z) < 25.0

    # independent projection: velodyne -> unrectified cam 0 -> rectified cam 0 -> camera 2 pixels
    c2c, v2c = _calib_by_hand(date / "calib_cam_to_cam.txt"), _calib_by_hand(date / "calib_velo_to_cam.txt")
    xyz = np.fromfile(scan, dtype=np.float32).reshape(-1, 4)[:, :3].astype(np.float64)
    xyz = xyz[xyz[:, 0] >= 0]
    cam0 = xyz @ v2c["R"].reshape(3, 3).T + v2c["T"]
    rect = cam0 @ c2c["R_rect_00"].reshape(3, 3).T
    P = c2c["P_rect_02"].reshape(3, 4)
    hom = rect @ P[:, :3].T + P[:, 3]
    col = np.round(hom[:, 0] / hom[:, 2]).astype(int) - 1
    row = np.round(hom[:, 1] / hom[:, 2]).astype(int) - 1
    inside = (hom[:, 2] > 0) & (col >= 0) & (row >= 0) & (col < 1242) & (row < 375)
    pix = row[inside] * 1242 + col[inside]
    uniq, counts = np.unique(pix, return_counts=True)
    alone = np.isin(pix, uniq[counts == 1])
    picks = np.flatnonzero(alone)[:: max(1, alone.sum() // 40)]
    np.testing.assert_allclose(depth.ravel()[pix[picks]], hom[inside][picks, 2], rtol=1e-6)
    # where several points share a pixel, the nearest wins
    shared = uniq[counts > 1][0]
    assert depth.ravel()[shared] == pytest.approx(hom[inside][pix == shared, 2].min(), rel=1e-6)
    assert np.count_nonzero(depth) == uniq.size

    vel = generate_depth_map(date, scan, cam=2, vel_depth=True)
    np.testing.assert_allclose(vel.ravel()[pix[picks]], xyz[inside][picks, 0], rtol=1e-6)
