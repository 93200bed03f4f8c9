"""KITTI depth layouts: annotated depth maps and the depth selection sets.

Annotated (``data_depth_annotated``; the drive folder may sit under ``train/`` or ``val/``)::

    <root>/[train|val/]<drive_folder>/proj_depth/groundtruth/image_0{2,3}/%010d.png

Depth selection (``<subset>`` is e.g. ``val_selection_cropped``)::

    <root>/<subset>/image/<drive>_image_%010d_image_0c.png
    <root>/<subset>/groundtruth_depth/<drive>_groundtruth_depth_%010d_image_0c.png
    <root>/<subset>/intrinsics/<drive>_image_%010d_image_0c.txt     (9 numbers, K row-major)
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jdof_pipe.data.kitti_raw import cam_for_side
from jdof_pipe.errors import UserError

_SELECTION = re.compile(r"(?P<drive>.+_sync)_image_(?P<frame>[0-9]{10})_image_(?P<cam>0[23])\.png")


def annotated_depth_path(root: str | Path, drive: str, frame: int, side: str) -> Path:
    """``<root>/<drive>/proj_depth/groundtruth/image_0c/%010d.png`` (not checked).

    ``drive`` is a drive folder name or a split folder ``<date>/<drive_folder>``.
    """
    cam = cam_for_side(side)
    name = drive.split("/")[-1]
    return Path(root) / name / "proj_depth" / "groundtruth" / f"image_0{cam}" / f"{frame:010d}.png"


def find_annotated_depth(root: str | Path, drive: str, frame: int, side: str) -> Path | None:
    """The annotated depth PNG under ``<root>``, ``<root>/train`` or ``<root>/val``, or None."""
    for base in (Path(root), Path(root) / "train", Path(root) / "val"):
        path = annotated_depth_path(base, drive, frame, side)
        if path.is_file():
            return path
    return None


@dataclass(frozen=True)
class SelectionSample:
    """One depth-selection frame; ``depth`` and ``intrinsics`` are None when absent."""

    drive: str
    frame: int
    cam: int
    image: Path
    depth: Path | None
    intrinsics: Path | None


def list_depth_selection(root: str | Path, subset: str = "val_selection_cropped") -> list[SelectionSample]:
    """All samples of ``<root>/<subset>/image``, sorted by file name."""
    base = Path(root) / subset
    images = base / "image"
    if not images.is_dir():
        raise UserError(f"{images}: KITTI depth selection image folder not found")
    samples = []
    for path in sorted(images.iterdir()):
        m = _SELECTION.fullmatch(path.name)
        if m is None:
            continue
        drive, frame, cam = m["drive"], m["frame"], m["cam"]
        depth = base / "groundtruth_depth" / f"{drive}_groundtruth_depth_{frame}_image_{cam}.png"
        intr = base / "intrinsics" / path.with_suffix(".txt").name
        samples.append(SelectionSample(
            drive=drive, frame=int(frame), cam=int(cam), image=path,
            depth=depth if depth.is_file() else None,
            intrinsics=intr if intr.is_file() else None,
        ))
    if not samples:
        raise UserError(f"{images}: no <drive>_image_%010d_image_0c.png files")
    return samples


def read_selection_intrinsics(path: str | Path) -> np.ndarray:
    """A depth-selection intrinsics file (9 numbers) as K ``(3, 3)`` float64."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: intrinsics file not found")
    try:
        values = [float(v) for v in path.read_text(encoding="utf-8").split()]
    except (ValueError, UnicodeDecodeError):
        raise UserError(f"{path}: intrinsics must be 9 numbers") from None
    if len(values) != 9:
        raise UserError(f"{path}: intrinsics must be 9 numbers, got {len(values)}")
    return np.array(values, dtype=np.float64).reshape(3, 3)
