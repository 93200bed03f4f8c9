"""Frames of a synthetic world (the ``synth`` stage's entry) with what scoring a segmentation needs.

For every frame t of every drive that has a successor: both images, the GT flow t -> t+1 (dense:
the flow PNG's values also where its valid bit is 0, e.g. sky), the valid mask (visible in both
frames), the object-id map, the ids of the moving cars, the GT depth, the camera pose t -> t+1
(``gt/poses.txt``) and K (``P_rect_02`` of ``<date>/calib_cam_to_cam.txt``, 0-based pixels).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from jdof_pipe.data.frames import read_rgb
from jdof_pipe.data.kitti_png import read_depth_png
from jdof_pipe.errors import UserError


@dataclass(frozen=True)
class SynthFrame:
    """One frame t: ``rgb``, ``rgb_next`` ``(H, W, 3)`` uint8; ``flow`` ``(H, W, 2)`` float32;
    ``valid`` ``(H, W)`` bool; ``obj`` ``(H, W)`` uint16 ids (0 = static world); ``moving``: ids of
    moving cars; ``kinds``: id -> kind (parked, oncoming, lead, crossing); ``depth`` ``(H, W)``
    float32 m (0 = none); ``T`` ``(4, 4)`` camera t -> t+1; ``K`` ``(3, 3)``."""

    drive: str
    t: int
    rgb: np.ndarray
    rgb_next: np.ndarray
    flow: np.ndarray
    valid: np.ndarray
    obj: np.ndarray
    moving: frozenset[int]
    kinds: dict[int, str]
    depth: np.ndarray
    T: np.ndarray
    K: np.ndarray


def read_flow_dense(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A KITTI flow PNG's flow everywhere (``(H, W, 2)`` float32) and its valid bit ``(H, W)``."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.ndim != 3 or img.dtype != np.uint16:
        raise UserError(f"{path}: not a KITTI flow PNG (16-bit, 3 channels)")
    rgb = img[:, :, ::-1]
    return (rgb[:, :, :2].astype(np.float32) - 2**15) / 64.0, rgb[:, :, 2] > 0


def rect_intrinsics(calib: Path, camera: int = 2) -> np.ndarray:
    """``(3, 3)`` K from ``P_rect_0<camera>`` of a KITTI ``calib_cam_to_cam.txt``."""
    key = f"P_rect_0{camera}"
    for line in calib.read_text(encoding="utf-8").splitlines():
        name, _, values = line.partition(":")
        if name.strip() == key:
            return np.array(values.split(), np.float64).reshape(3, 4)[:, :3]
    raise UserError(f"{calib}: no {key} line")


@dataclass(frozen=True)
class DriveGT:
    """What every frame of one drive shares: its folder, ``K`` ``(3, 3)``, the moving car ids,
    id -> kind, and the camera poses t -> t+1 ``(F - 1, 3, 4)``."""

    path: Path
    K: np.ndarray
    moving: frozenset[int]
    kinds: dict[int, str]
    poses: np.ndarray


def drive_gt(drive: Path) -> DriveGT:
    """Read one drive folder's calibration, ``gt/objects.json`` and ``gt/poses.txt``."""
    objects = json.loads((drive / "gt/objects.json").read_text(encoding="utf-8"))
    return DriveGT(path=drive, K=rect_intrinsics(drive.parent / "calib_cam_to_cam.txt"),
                   moving=frozenset(int(o["id"]) for o in objects if o["moving"]),
                   kinds={int(o["id"]): str(o["kind"]) for o in objects},
                   poses=np.loadtxt(drive / "gt/poses.txt", ndmin=2).reshape(-1, 3, 4))


def read_frame(d: DriveGT, t: int) -> SynthFrame:
    """Frame ``t`` of the drive (``0 <= t < len(d.poses)``: it has a successor)."""
    if not 0 <= t < len(d.poses):
        raise UserError(f"{d.path}: frame {t} has no ground truth t -> t+1 (frames 0..{len(d.poses) - 1})")
    drive, name = d.path, f"{t:010d}.png"
    flow, valid = read_flow_dense(drive / "gt/flow" / name)
    T = np.eye(4)
    T[:3] = d.poses[t]
    return SynthFrame(
        drive=drive.name, t=t, rgb=read_rgb(drive / "image_02/data" / name),
        rgb_next=read_rgb(drive / f"image_02/data/{t + 1:010d}.png"), flow=flow, valid=valid,
        obj=cv2.imread(str(drive / "gt/obj" / name), cv2.IMREAD_UNCHANGED), moving=d.moving, kinds=d.kinds,
        depth=read_depth_png(drive / "proj_depth/groundtruth/image_02" / name), T=T, K=d.K)


def synth_frames(root: Path, drives: int | None = None) -> Iterator[SynthFrame]:
    """Every frame with a successor of the first ``drives`` drives (None = all) under ``root``."""
    for drive in sorted(Path(root).glob("*/*_sync"))[:drives]:
        d = drive_gt(drive)
        for t in range(len(d.poses)):
            yield read_frame(d, t)
