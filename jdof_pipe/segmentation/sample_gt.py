"""The synthetic world's ground truth of one shard sample, at the sample's working size.

A shard entry built from a ``synth`` dataset records the synth stage's entry as its ``dataset``
input; that entry's folder is the world (a KITTI raw root with exact GT, :mod:`.synth_frames`).
A sample (the shard's per-sample ``meta``: drive, frame, side, crop_box) is frame ``frame`` of
its drive. The GT is the left camera's (image_02) and t -> t+1: right-camera samples have none,
and a shard with a stride other than 1 pairs frames the GT flow does not.

An object's *own motion* is the median over its pixels visible in both frames (GT flow valid;
all its pixels when none is: the GT flow is dense) of ``|GT flow - the flow of a static point at
that depth|`` (:func:`.gt_motion.static_flow`), in px of the working size (both components
scaled by the crop-and-resize the shard applied).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import cv2
import numpy as np

from jdof_pipe.cache.entry import Entry
from jdof_pipe.cache.lineage import recorded_input, upstream_entry
from jdof_pipe.segmentation.gt_motion import static_flow
from jdof_pipe.segmentation.synth_frames import DriveGT, SynthFrame, drive_gt, read_frame


@dataclass(frozen=True)
class ObjectGT:
    """``obj`` ``(h, w)`` int32 object ids at the working size (nearest; 0 = static world);
    ``motion``: own motion (px at the working size) of each moving object id in the crop."""

    obj: np.ndarray
    motion: dict[int, float]


def object_gt(frame: SynthFrame, crop_box: tuple[int, int, int, int], shape: tuple[int, int]) -> ObjectGT:
    """The frame's object ids and moving objects' own motion after cropping to ``crop_box``
    ``(left, top, right, bottom)`` and resizing to ``shape = (h, w)`` (module docstring)."""
    left, top, right, bottom = crop_box
    h, w = shape
    sx, sy = w / (right - left), h / (bottom - top)
    own = (frame.flow - static_flow(frame.depth, frame.T, frame.K))[top:bottom, left:right]
    mag = np.hypot(own[..., 0] * sx, own[..., 1] * sy)
    obj = frame.obj[top:bottom, left:right]
    valid = frame.valid[top:bottom, left:right]
    motion = {}
    for oid in sorted(frame.moving):
        o = obj == oid
        if o.any():
            seen = o & valid
            motion[int(oid)] = float(np.median(mag[seen] if seen.any() else mag[o]))
    small = obj if obj.shape == (h, w) else cv2.resize(obj, (w, h), interpolation=cv2.INTER_NEAREST_EXACT)
    return ObjectGT(obj=small.astype(np.int32), motion=motion)


class SynthWorld:
    """The world at ``root``; reads each drive's shared GT once."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self._drives: dict[str, DriveGT] = {}

    def _drive(self, name: str) -> DriveGT | None:
        if name not in self._drives:
            found = sorted(self.root.glob(f"*/{name}"))
            if not found:
                return None
            self._drives[name] = drive_gt(found[0])
        return self._drives[name]

    def sample(self, meta: Mapping[str, Any], shape: tuple[int, int]) -> ObjectGT | None:
        """The GT of the sample with shard ``meta`` at ``shape = (h, w)``; None when it has none
        (a right-camera sample, a drive or frame the world lacks)."""
        if meta.get("side", "l") != "l" or "drive" not in meta or "frame" not in meta:
            return None
        d = self._drive(str(meta["drive"]))
        t = int(meta["frame"])
        if d is None or not 0 <= t < len(d.poses):
            return None
        frame = read_frame(d, t)
        crop = tuple(int(v) for v in meta.get("crop_box") or (0, 0, frame.obj.shape[1], frame.obj.shape[0]))
        return object_gt(frame, crop, shape)  # type: ignore[arg-type]


def world_of(shards: Entry) -> tuple[SynthWorld | None, str | None]:
    """``(world, None)`` when the shard entry's samples come from the synth stage's world with a GT
    flow per sample, else ``(None, why not)``."""
    meta = shards.meta() or {}
    params = meta.get("params", {})
    if recorded_input(shards, "dataset") is None:
        fmt = (meta.get("extra") or {}).get("format", "?")
        return None, f"dataset {params.get('dataset')!r} (format {fmt}) is not the synthetic world: no ground truth"
    if int(params.get("stride", 1)) != 1:
        return None, f"shard stride {params['stride']}: the world's GT flow pairs frames t and t+1 only"
    return SynthWorld(upstream_entry(shards, "dataset", "the synthetic world's ground truth").path), None
