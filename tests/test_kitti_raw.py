"""KITTI raw layout, sample keys and triplet enumeration (a synthetic tree and the real drive 0013)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from jdof_pipe.data.calib import scale_intrinsics
from jdof_pipe.data.kitti import Triplet, enumerate_kitti_triplets, image_path, parse_split_file, sanitize_key
from jdof_pipe.data.kitti_raw import drive_dir, find_image, velodyne_path
from jdof_pipe.data.splits import SplitEntry, write_split_file
from jdof_pipe.errors import UserError

DRIVE = "2011_09_26/2011_09_26_drive_0013_sync"


def _tree(root: Path, left: dict[int, str], right: dict[int, str]) -> Path:
    """A KITTI raw tree with empty image files; K = [[100, 0, 49.5], [0, 100, 24.5]] at 100x50."""
    date = root / "2011_09_26"
    for cam, frames in ((2, left), (3, right)):
        d = date / "2011_09_26_drive_0013_sync" / f"image_0{cam}" / "data"
        d.mkdir(parents=True)
        for f, ext in frames.items():
            (d / f"{f:010d}{ext}").write_bytes(b"")
    p = "1.0e+02 0 4.95e+01 {} 0 1.0e+02 2.45e+01 0 0 0 1 0"
    (date / "calib_cam_to_cam.txt").write_text(
        "calib_time: 09-Jan-2012 13:57:47\nS_rect_02: 100 50\nS_rect_03: 100 50\n"
        f"P_rect_02: {p.format(4.4)}\nP_rect_03: {p.format(-33.9)}\n")
    return root


def test_image_resolution_png_then_jpg(tmp_path: Path) -> None:
    root = _tree(tmp_path, {0: ".png", 1: ".jpg"}, {0: ".jpg"})
    (root / DRIVE / "image_02/data/0000000000.jpg").write_bytes(b"")
    drive = drive_dir(root, DRIVE)
    assert find_image(drive, 0, "l").name == "0000000000.png"
    assert find_image(drive, 1, "l").name == "0000000001.jpg"
    assert find_image(drive, 0, "r") == drive / "image_03/data/0000000000.jpg"
    assert find_image(drive, 2, "l") is None
    with pytest.raises(UserError, match="0000000002"):
        image_path(root, DRIVE, 2, "l")
    assert velodyne_path(root, DRIVE, 7) == root / DRIVE / "velodyne_points/data/0000000007.bin"


def test_missing_date_or_drive_is_user_error_naming_path(tmp_path: Path) -> None:
    root = _tree(tmp_path, {0: ".png"}, {})
    with pytest.raises(UserError, match="2011_09_28"):
        drive_dir(root, "2011_09_28/2011_09_28_drive_0001_sync")
    with pytest.raises(UserError, match="2011_09_26_drive_0099_sync"):
        enumerate_kitti_triplets(root, [SplitEntry("2011_09_26/2011_09_26_drive_0099_sync", 1, "l")], 50, 25)


@pytest.mark.parametrize("key", ["", "..", "a..b", "a/b", "/abs", "a\\b", "a b", ".hidden", "x\n", "d\u00e9j\u00e0", "a.b", "x" * 81])
def test_sanitize_key_rejects(key: str) -> None:
    with pytest.raises(UserError):
        sanitize_key(key)


def test_sanitize_key_accepts_unchanged() -> None:
    for key in ("2011_09_26_drive_0013_sync_0000000002_l", "bad-honnef_000000_000123"):
        assert sanitize_key(key) == key


def test_triplets_skip_missing_neighbours_and_duplicates(tmp_path: Path) -> None:
    root = _tree(tmp_path, {f: ".png" for f in range(5)} | {5: ".jpg"}, {0: ".png", 2: ".png", 4: ".png"})
    entries = [SplitEntry(DRIVE, f, "l") for f in range(6)] + [SplitEntry(DRIVE, 2, "r"), SplitEntry(DRIVE, 3, "l")]
    triplets, skipped = enumerate_kitti_triplets(root, entries, 50, 25, stride=2)
    assert [t.key for t in triplets] == ["2011_09_26_drive_0013_sync_0000000002_l",
                                         "2011_09_26_drive_0013_sync_0000000003_l",
                                         "2011_09_26_drive_0013_sync_0000000002_r"]
    reasons = {s.key: s.reason for s in skipped}
    assert set(reasons) == {f"2011_09_26_drive_0013_sync_000000000{f}_l" for f in (0, 1, 4, 5, 3)}
    assert "t-2" in reasons["2011_09_26_drive_0013_sync_0000000000_l"]
    assert "t+2" in reasons["2011_09_26_drive_0013_sync_0000000004_l"]
    assert "duplicate" in reasons["2011_09_26_drive_0013_sync_0000000003_l"]
    t = triplets[1]
    assert Path(t.prev).name == "0000000001.png" and Path(t.next).name == "0000000005.jpg"
    assert (t.orig_size, t.size, t.crop_box, t.dataset, t.frame) == ((100, 50), (50, 25), (0, 0, 100, 50), "kitti", 3)
    # 100x50 -> 50x25: f = 50, c = (c + 0.5) / 2 - 0.5
    np.testing.assert_allclose(t.K_array(), [[50, 0, 24.5], [0, 50, 12.0], [0, 0, 1]])
    assert triplets[2].side == "r" and "image_03" in triplets[2].cur


def test_triplet_row_round_trip_through_arrow(tmp_path: Path) -> None:
    root = _tree(tmp_path, {f: ".png" for f in range(3)}, {})
    triplets, _ = enumerate_kitti_triplets(root, [SplitEntry(DRIVE, 1, "l")], 50, 25, dataset="synth")
    assert [t.dataset for t in triplets] == ["synth"]
    rows = pa.Table.from_pylist([t.to_row() for t in triplets]).to_pylist()
    assert [Triplet.from_row(r) for r in rows] == triplets


def test_real_drive_0013_triplets(real_data: Path, tmp_path: Path) -> None:
    root = real_data / "kitti_raw"
    split = tmp_path / "split.txt"
    write_split_file(split, [SplitEntry(DRIVE, f, "l") for f in range(5)])
    triplets, skipped = enumerate_kitti_triplets(root, parse_split_file(split), 416, 128)
    assert [t.frame for t in triplets] == [1, 2, 3]
    assert [s.key for s in skipped] == [f"2011_09_26_drive_0013_sync_000000000{f}_l" for f in (0, 4)]
    for t in triplets:
        assert all(Path(p).is_file() for p in (t.prev, t.cur, t.next))
    K = scale_intrinsics(np.array([[721.5377, 0, 609.5593], [0, 721.5377, 172.854], [0, 0, 1]]), (1242, 375), (416, 128))
    np.testing.assert_allclose(triplets[0].K_array(), K, atol=1e-9)
    assert triplets[0].orig_size == (1242, 375)


def test_real_eigen_entries_of_drive_0013(real_data: Path) -> None:
    entries = parse_split_file(real_data / "monodepth2_splits/eigen/test_files.txt")
    ours = [e for e in entries if e.folder == DRIVE]
    assert len(ours) == 25
    found = [e.frame for e in ours if find_image(drive_dir(real_data / "kitti_raw", DRIVE), e.frame, e.side)]
    assert found == [0]  # frames 0-4 are on disk; the split lists 0, 5, 10, ...
    triplets, skipped = enumerate_kitti_triplets(real_data / "kitti_raw", ours, 416, 128)
    assert triplets == [] and len(skipped) == 25
    assert skipped[ours.index(SplitEntry(DRIVE, 0, "l"))].reason.startswith("missing frame t-1 in ")
    assert skipped[ours.index(SplitEntry(DRIVE, 5, "l"))].reason.startswith("missing frame t, t+1 in ")
    assert sum(s.reason.startswith("missing frame t-1, t, t+1 in ") for s in skipped) == 23
    with pytest.raises(UserError, match="2011_09_26_drive_0002_sync"):
        enumerate_kitti_triplets(real_data / "kitti_raw", entries, 416, 128)
