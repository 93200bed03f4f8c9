"""KITTI calib files and intrinsics scaling: parsing, errors, real calib values, resize geometry."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from jdof_pipe.data.calib import rect_intrinsics, scale_intrinsics, velo_to_image
from jdof_pipe.data.kitti import read_calib_file
from jdof_pipe.data.kitti_raw import kitti_intrinsics
from jdof_pipe.errors import UserError


def test_read_calib_file_parses_numbers_and_leaves_out_text(tmp_path: Path) -> None:
    path = tmp_path / "calib.txt"
    path.write_text("calib_time: 09-Jan-2012 13:57:47\n\nS_rect_02: 1.242000e+03 3.750000e+02\n"
                    "T: -4.069766e-03 -7.631618e-02 -2.717806e-01\n")
    calib = read_calib_file(path)
    assert set(calib) == {"S_rect_02", "T"}
    np.testing.assert_array_equal(calib["S_rect_02"], [1242.0, 375.0])
    np.testing.assert_array_equal(calib["T"], [-4.069766e-03, -7.631618e-02, -2.717806e-01])
    assert calib["T"].dtype == np.float64


def test_read_calib_file_errors_name_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.txt"
    path.write_text("R: 1 0 0\nthis line has no colon\n")
    with pytest.raises(UserError, match=r"bad\.txt:2"):
        read_calib_file(path)
    with pytest.raises(UserError, match="missing.txt"):
        read_calib_file(tmp_path / "missing.txt")


def test_missing_or_short_key_is_user_error_naming_file_and_key(tmp_path: Path) -> None:
    (tmp_path / "calib_velo_to_cam.txt").write_text("R: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\n")
    (tmp_path / "calib_cam_to_cam.txt").write_text("S_rect_02: 20 10\nP_rect_02: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(UserError, match=r"calib_cam_to_cam\.txt.*'R_rect_00'"):
        velo_to_image(tmp_path, 2)
    (tmp_path / "calib_cam_to_cam.txt").write_text("S_rect_02: 20 10\nP_rect_02: 1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(UserError, match=r"calib_cam_to_cam\.txt.*'P_rect_02' has 11 values"):
        rect_intrinsics(tmp_path, 2)
    with pytest.raises(UserError, match="camera index"):
        rect_intrinsics(tmp_path, 5)


def test_real_calib_files_parse(real_data: Path) -> None:
    calib = read_calib_file(real_data / "kitti_raw/2011_09_26/calib_cam_to_cam.txt")
    assert "calib_time" not in calib
    np.testing.assert_array_equal(calib["P_rect_02"][[0, 2, 3, 6, 11]],
                                  [7.215377e02, 6.095593e02, 4.485728e01, 1.728540e02, 2.745884e-03])
    sizes = {"2011_09_28": (1224, 370), "2011_09_29": (1238, 374), "2011_09_30": (1226, 370),
             "2011_10_03": (1241, 376)}
    for date, size in sizes.items():
        K, orig = rect_intrinsics(real_data / "kitti_raw_calib_other_dates" / date, 2)
        assert orig == size
        assert K[2].tolist() == [0.0, 0.0, 1.0] and K[0, 1] == 0.0


def test_real_K_scaled_to_416x128(real_data: Path) -> None:
    K, orig = kitti_intrinsics(real_data / "kitti_raw/2011_09_26", "l", (416, 128))
    assert orig == (1242, 375)
    sx, sy = 416 / 1242, 128 / 375
    expected = [[721.5377 * sx, 0.0, (609.5593 + 0.5) * sx - 0.5],
                [0.0, 721.5377 * sy, (172.8540 + 0.5) * sy - 0.5],
                [0.0, 0.0, 1.0]]
    np.testing.assert_allclose(K, expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(K[[0, 1, 0, 1], [0, 1, 2, 2]], [241.67446, 246.28487, 203.83548, 58.67150],
                               atol=1e-5)
    K_r, _ = kitti_intrinsics(real_data / "kitti_raw/2011_09_26", "r", (416, 128))
    np.testing.assert_allclose(K_r, K)  # rectified: both cameras share K, only P's 4th column differs


@pytest.mark.parametrize("interpolation", [cv2.INTER_LINEAR, cv2.INTER_AREA])
def test_scaled_K_matches_where_cv2_resize_moves_a_point(interpolation: int) -> None:
    """A blob at a projected sub-pixel position, resized with cv2, sits where the scaled K says."""
    K = np.array([[700.0, 0.0, 610.3], [0.0, 700.0, 172.6], [0.0, 0.0, 1.0]])
    point = np.array([1.3, -0.4, 12.0])
    u, v = (K @ point)[:2] / point[2]
    yy, xx = np.mgrid[0:375, 0:1242]
    img = np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 6.0**2))
    small = cv2.resize(img, (414, 125), interpolation=interpolation)
    ys, xs = np.mgrid[0:125, 0:414]
    centroid = np.array([(small * xs).sum(), (small * ys).sum()]) / small.sum()
    Ks = scale_intrinsics(K, (1242, 375), (414, 125))
    projected = (Ks @ point)[:2] / point[2]
    np.testing.assert_allclose(centroid, projected, atol=0.03)
