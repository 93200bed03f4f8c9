"""KITTI depth annotated / depth selection layouts, and the real depth PNG."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from jdof_pipe.data.kitti import find_annotated_depth, list_depth_selection, read_depth_png
from jdof_pipe.data.kitti_depth import annotated_depth_path, read_selection_intrinsics
from jdof_pipe.errors import UserError


def _touch(path: Path, data: bytes = b"") -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)


def test_annotated_depth_paths(tmp_path: Path) -> None:
    folder = "2011_09_26/2011_09_26_drive_0013_sync"
    assert annotated_depth_path(tmp_path, folder, 5, "r") == (
        tmp_path / "2011_09_26_drive_0013_sync/proj_depth/groundtruth/image_03/0000000005.png")
    target = tmp_path / "val/2011_09_26_drive_0013_sync/proj_depth/groundtruth/image_02/0000000005.png"
    _touch(target)
    assert find_annotated_depth(tmp_path, folder, 5, "l") == target
    assert find_annotated_depth(tmp_path, folder, 6, "l") is None
    assert find_annotated_depth(tmp_path, folder, 5, "r") is None


def test_depth_selection_layout(tmp_path: Path) -> None:
    base = tmp_path / "val_selection_cropped"
    _touch(base / "image/2011_09_26_drive_0002_sync_image_0000000005_image_02.png")
    _touch(base / "image/2011_09_26_drive_0002_sync_image_0000000006_image_03.png")
    _touch(base / "groundtruth_depth/2011_09_26_drive_0002_sync_groundtruth_depth_0000000005_image_02.png")
    _touch(base / "intrinsics/2011_09_26_drive_0002_sync_image_0000000005_image_02.txt",
           b"721.5377 0.0 596.5593 0.0 721.5377 149.854 0.0 0.0 1.0\n")
    a, b = list_depth_selection(tmp_path)
    assert (a.drive, a.frame, a.cam, b.frame, b.cam) == ("2011_09_26_drive_0002_sync", 5, 2, 6, 3)
    assert a.depth is not None and b.depth is None and b.intrinsics is None
    np.testing.assert_array_equal(read_selection_intrinsics(a.intrinsics),
                                  [[721.5377, 0, 596.5593], [0, 721.5377, 149.854], [0, 0, 1]])
    _touch(base / "intrinsics/bad.txt", b"1 2 3\n")
    with pytest.raises(UserError, match=r"bad\.txt"):
        read_selection_intrinsics(base / "intrinsics/bad.txt")
    with pytest.raises(UserError, match="image"):
        list_depth_selection(tmp_path, subset="test_depth_prediction_anonymous")


def test_real_depth_selection_png(real_data: Path) -> None:
    (s,) = list_depth_selection(real_data / "kitti_depth_selection")
    assert (s.drive, s.frame, s.cam, s.intrinsics) == ("2011_09_26_drive_0002_sync", 53, 2, None)
    depth = read_depth_png(s.depth)
    assert depth.shape == (352, 1216) and depth.dtype == np.float32
    assert depth.max() == pytest.approx(83.9, abs=0.05)
    assert (depth > 0).mean() == pytest.approx(0.265, abs=5e-4)
    raw = cv2.imread(str(s.depth), cv2.IMREAD_ANYDEPTH)
    np.testing.assert_array_equal(depth * 256.0, raw.astype(np.float32))
