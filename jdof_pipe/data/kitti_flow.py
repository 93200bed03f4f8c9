"""The KITTI Flow 2015 layout.

::

    <root>/<split>/image_2/%06d_10.png, %06d_11.png    frames t, t+1
    <root>/<split>/flow_occ/%06d_10.png                GT flow, all pixels (folder name a parameter)
    <root>/<split>/flow_noc/%06d_10.png                GT flow, non-occluded pixels (optional)
    <root>/<split>/obj_map/%06d_10.png                 moving-object map (optional)
    <root>/<split>/calib_cam_to_cam/%06d.txt           calibration (optional)

Optional files that are absent are ``None``; the testing split has no GT at all.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from jdof_pipe.errors import UserError

_FRAME_10 = re.compile(r"([0-9]{6})_10\.png")


@dataclass(frozen=True)
class FlowSample:
    """One Flow 2015 sample; ``index`` is its 6-digit number."""

    index: int
    image1: Path
    image2: Path
    flow: Path | None
    flow_noc: Path | None
    obj_map: Path | None
    calib: Path | None

    @property
    def key(self) -> str:
        """``kitti_flow_000000``."""
        return f"kitti_flow_{self.index:06d}"


def _optional(path: Path) -> Path | None:
    return path if path.is_file() else None


def list_flow2015_samples(
    root: str | Path,
    split: str = "training",
    flow_dir: str = "flow_occ",
    noc_dir: str = "flow_noc",
) -> list[FlowSample]:
    """All ``%06d_10.png`` samples under ``<root>/<split>/image_2``, by index.

    A missing ``image_2`` folder, no sample at all, or a missing second frame is a UserError.
    """
    base = Path(root) / split
    images = base / "image_2"
    if not images.is_dir():
        raise UserError(f"{images}: KITTI Flow 2015 image folder not found")
    indices = sorted(int(m.group(1)) for p in images.iterdir() if (m := _FRAME_10.fullmatch(p.name)))
    if not indices:
        raise UserError(f"{images}: no %06d_10.png frames")
    samples = []
    for i in indices:
        image2 = images / f"{i:06d}_11.png"
        if not image2.is_file():
            raise UserError(f"{image2}: second frame of sample {i:06d} not found")
        samples.append(FlowSample(
            index=i,
            image1=images / f"{i:06d}_10.png",
            image2=image2,
            flow=_optional(base / flow_dir / f"{i:06d}_10.png"),
            flow_noc=_optional(base / noc_dir / f"{i:06d}_10.png"),
            obj_map=_optional(base / "obj_map" / f"{i:06d}_10.png"),
            calib=_optional(base / "calib_cam_to_cam" / f"{i:06d}.txt"),
        ))
    return samples
