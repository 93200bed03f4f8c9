"""Read one evaluation frame's GT depth and (synthetic world) dynamic-pixel mask."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from jdof_pipe.data.kitti import generate_depth_map, read_depth_png
from jdof_pipe.errors import UserError
from jdof_pipe.evaluation.gt_frames import GTFrame


def load_gt_depth(frame: GTFrame, protocol: str) -> np.ndarray:
    """``(H, W)`` float32 metres, 0 = no GT.

    eigen: ``generate_depth_map(calib_dir, velodyne, cam, vel_depth=True)`` at the camera's full
    (``S_rect``) size, as the standard Eigen export stores it; otherwise the depth PNG.
    """
    if protocol == "eigen":
        if frame.calib_dir is None:
            raise UserError(f"sample {frame.key}: the eigen protocol needs a calib folder")
        return generate_depth_map(frame.calib_dir, frame.source, cam=frame.cam, vel_depth=True)
    return read_depth_png(frame.source)


def moving_ids(objects_json: str | Path) -> np.ndarray:
    """Ids of the moving objects listed in a synthetic drive's ``gt/objects.json``."""
    path = Path(objects_json)
    try:
        objects = json.loads(path.read_text(encoding="utf-8"))
        return np.array(sorted(int(o["id"]) for o in objects if o["moving"]), dtype=np.int64)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UserError(f"{path}: not a readable objects.json ({type(exc).__name__}: {exc})") from None


def load_dynamic_mask(frame: GTFrame, shape: tuple[int, int]) -> np.ndarray | None:
    """``(H, W)`` bool: pixels of moving objects (None when the frame has no object ids).

    The object-id map is resized nearest-neighbour to the GT ``shape = (H, W)`` if it differs.
    """
    if frame.obj is None or frame.objects is None:
        return None
    ids = cv2.imread(frame.obj, cv2.IMREAD_UNCHANGED)
    if ids is None or ids.ndim != 2:
        raise UserError(f"{frame.obj}: not a single-channel object-id PNG (sample {frame.key})")
    mask = np.isin(ids.astype(np.int64), moving_ids(frame.objects))
    if mask.shape != tuple(shape):
        mask = cv2.resize(mask.astype(np.uint8), (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST) > 0
    return mask
