"""KITTI Flow 2015 layout, and the real flow PNG through the public kitti API."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from jdof_pipe.data.kitti import list_flow2015_samples, read_flow_png, write_flow_png
from jdof_pipe.errors import UserError


def _touch(path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"")


def test_layout_with_optional_files_absent(tmp_path: Path) -> None:
    t = tmp_path / "training"
    for name in ("image_2/000000_10.png", "image_2/000000_11.png", "image_2/000007_10.png",
                 "image_2/000007_11.png", "image_2/readme.txt", "flow_occ/000000_10.png",
                 "flow_occ/000007_10.png", "obj_map/000007_10.png", "calib_cam_to_cam/000000.txt"):
        _touch(t / name)
    s0, s7 = list_flow2015_samples(tmp_path)
    assert (s0.index, s7.index, s7.key) == (0, 7, "kitti_flow_000007")
    assert s0.image2 == t / "image_2/000000_11.png" and s0.flow == t / "flow_occ/000000_10.png"
    assert s0.flow_noc is None and s0.obj_map is None and s0.calib == t / "calib_cam_to_cam/000000.txt"
    assert s7.obj_map == t / "obj_map/000007_10.png" and s7.calib is None
    (s0_noc,) = [s for s in list_flow2015_samples(tmp_path, flow_dir="flow_noc") if s.index == 0]
    assert s0_noc.flow is None


def test_layout_errors(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="image_2"):
        list_flow2015_samples(tmp_path)
    _touch(tmp_path / "training/image_2/000003_10.png")
    with pytest.raises(UserError, match="000003_11.png"):
        list_flow2015_samples(tmp_path)


def test_real_flow_sample_and_png(real_data: Path, tmp_path: Path) -> None:
    (s,) = list_flow2015_samples(real_data / "kitti_flow2015", flow_dir="flow_gt_occ_or_noc")
    assert s.index == 0 and s.flow is not None and s.flow_noc is None and s.obj_map is None
    flow, valid = read_flow_png(s.flow)
    assert flow.shape == (375, 1242, 2) and flow.dtype == np.float32
    assert valid.mean() == pytest.approx(0.162, abs=5e-4) and valid.sum() == 75453
    raw = cv2.imread(str(s.flow), cv2.IMREAD_UNCHANGED)  # uint16 BGR: B = valid, G = v, R = u
    np.testing.assert_array_equal(valid, raw[:, :, 0] > 0)
    np.testing.assert_array_equal(flow[valid, 0], (raw[valid][:, 2].astype(np.float64) - 32768) / 64)
    np.testing.assert_array_equal(flow[valid, 1], (raw[valid][:, 1].astype(np.float64) - 32768) / 64)
    # PROVENANCE: 297 valid pixels map outside frame 2
    yy, xx = np.mgrid[0:375, 0:1242]
    x2, y2 = xx + flow[:, :, 0], yy + flow[:, :, 1]
    assert (valid & ((x2 < 0) | (x2 > 1241) | (y2 < 0) | (y2 > 374))).sum() == 297

    write_flow_png(tmp_path / "again.png", flow, valid)
    again = cv2.imread(str(tmp_path / "again.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(again[valid], raw[valid])
    flow2, valid2 = read_flow_png(tmp_path / "again.png")
    np.testing.assert_array_equal(flow2, flow)
    np.testing.assert_array_equal(valid2, valid)


def test_png_writers_leave_no_temp_files(tmp_path) -> None:
    import numpy as np

    from jdof_pipe.data.kitti_png import write_depth_png, write_flow_png

    write_flow_png(tmp_path / "f.png", np.zeros((4, 5, 2), np.float32))
    write_depth_png(tmp_path / "d.png", np.ones((4, 5), np.float32))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.png", "f.png"]
