"""The KITTI raw layout.

::

    <root>/<date>/calib_cam_to_cam.txt, calib_velo_to_cam.txt
    <root>/<date>/<date>_drive_NNNN_sync/image_02/data/%010d.png   (left, "l"; .jpg accepted)
    <root>/<date>/<date>_drive_NNNN_sync/image_03/data/%010d.png   (right, "r")
    <root>/<date>/<date>_drive_NNNN_sync/velodyne_points/data/%010d.bin

A drive folder is named as in split files: ``<date>/<drive_folder>``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jdof_pipe.data.calib import rect_intrinsics, scale_intrinsics
from jdof_pipe.errors import UserError

SIDE_TO_CAM = {"l": 2, "r": 3}
IMAGE_EXTS = (".png", ".jpg")


def cam_for_side(side: str) -> int:
    """``"l"`` -> 2, ``"r"`` -> 3."""
    if side not in SIDE_TO_CAM:
        raise UserError(f"side must be 'l' or 'r', got {side!r}")
    return SIDE_TO_CAM[side]


def date_dir(root: str | Path, date: str) -> Path:
    """``<root>/<date>``, which holds the calib files; a UserError when it is missing."""
    path = Path(root) / date
    if not path.is_dir():
        raise UserError(f"{path}: KITTI raw date folder not found")
    return path


def drive_dir(root: str | Path, folder: str) -> Path:
    """``<root>/<date>/<drive_folder>`` for ``folder = "<date>/<drive_folder>"``; must exist."""
    date, _, drive = folder.partition("/")
    date_dir(root, date)
    path = Path(root) / date / drive
    if not drive or not path.is_dir():
        raise UserError(f"{path}: KITTI raw drive folder not found")
    return path


def find_image(drive_path: str | Path, frame: int, side: str) -> Path | None:
    """The frame's image in a drive folder (``.png``, then ``.jpg``), or None if neither exists."""
    base = Path(drive_path) / f"image_0{cam_for_side(side)}" / "data" / f"{frame:010d}"
    for ext in IMAGE_EXTS:
        if base.with_suffix(ext).is_file():
            return base.with_suffix(ext)
    return None


def image_path(root: str | Path, folder: str, frame: int, side: str) -> Path:
    """Like :func:`find_image` from the dataset root, but a missing image is a UserError."""
    drive = drive_dir(root, folder)
    path = find_image(drive, frame, side)
    if path is None:
        raise UserError(f"{drive}: no image_0{cam_for_side(side)}/data/{frame:010d}.png or .jpg")
    return path


def velodyne_path(root: str | Path, folder: str, frame: int) -> Path:
    """``.../velodyne_points/data/%010d.bin`` (not checked for existence)."""
    return Path(root) / folder / "velodyne_points" / "data" / f"{frame:010d}.bin"


def kitti_intrinsics(
    calib_dir: str | Path, side: str, size: tuple[int, int] | None = None
) -> tuple[np.ndarray, tuple[int, int]]:
    """K ``(3, 3)`` of the rectified camera of ``side``, scaled to ``size = (w, h)`` if given,
    and the original ``S_rect`` size ``(w, h)``."""
    K, orig = rect_intrinsics(calib_dir, cam_for_side(side))
    if size is not None:
        K = scale_intrinsics(K, orig, size)
    return K, orig
