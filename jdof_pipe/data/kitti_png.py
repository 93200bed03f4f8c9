"""KITTI's 16-bit PNG encodings of optical flow and depth (DESIGN §4).

* Flow PNG: uint16 RGB, channels (u, v, valid); ``flow = (value - 2**15) / 64`` pixels,
  ``valid = B > 0``. cv2 stores channels as BGR, so the channel order is reversed on I/O.
* Depth PNG: uint16 single channel, ``depth = value / 256`` metres, 0 = no measurement.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from jdof_pipe.atomic import write_bytes
from jdof_pipe.errors import UserError


def _imread16(path: Path, flags: int) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: file not found")
    img = cv2.imread(str(path), flags)
    if img is None:
        raise UserError(f"{path}: not a readable PNG (empty or corrupt)")
    if img.dtype != np.uint16:
        raise UserError(f"{path}: expected a 16-bit PNG, got {img.dtype}")
    return img


def _imwrite(path: Path, img: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise OSError(f"cv2 could not encode {path}")
    write_bytes(Path(path), buf.tobytes())


def read_flow_png(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Decode a KITTI flow PNG to ``(flow[H,W,2] float32 px, valid[H,W] bool)``."""
    img = _imread16(Path(path), cv2.IMREAD_UNCHANGED)
    if img.ndim != 3 or img.shape[2] != 3:
        raise UserError(f"{path}: expected a 3-channel flow PNG, got shape {img.shape}")
    rgb = img[:, :, ::-1].astype(np.float32)
    flow = (rgb[:, :, :2] - 2.0**15) / 64.0
    valid = img[:, :, 0] > 0  # B in cv2's BGR order is KITTI's valid channel
    flow[~valid] = 0.0
    return flow.astype(np.float32), valid


def encode_flow_png(flow: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """``flow[H,W,2]`` (px) -> uint16 ``[H,W,3]`` in cv2's BGR order, ready for ``cv2.imwrite``."""
    flow = np.asarray(flow, dtype=np.float64)
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise ValueError(f"flow must be (H, W, 2), got {flow.shape}")
    if valid is None:
        valid = np.ones(flow.shape[:2], dtype=bool)
    enc = np.clip(np.round(flow * 64.0 + 2.0**15), 0, 65535).astype(np.uint16)
    out = np.zeros(flow.shape[:2] + (3,), dtype=np.uint16)
    out[:, :, 2] = enc[:, :, 0]  # R = u
    out[:, :, 1] = enc[:, :, 1]  # G = v
    out[:, :, 0] = np.asarray(valid, dtype=bool).astype(np.uint16)  # B = valid
    return out


def write_flow_png(path: str | Path, flow: np.ndarray, valid: np.ndarray | None = None) -> None:
    """Write ``flow[H,W,2]`` (px) and an optional ``valid[H,W]`` mask as a KITTI flow PNG."""
    _imwrite(Path(path), encode_flow_png(flow, valid))


def read_depth_png(path: str | Path) -> np.ndarray:
    """Decode a KITTI depth PNG to ``depth[H,W] float32`` metres (0 = no GT)."""
    img = _imread16(Path(path), cv2.IMREAD_ANYDEPTH)
    if img.ndim != 2:
        raise UserError(f"{path}: expected a single-channel depth PNG, got shape {img.shape}")
    return img.astype(np.float32) / 256.0


def encode_depth_png(depth: np.ndarray) -> np.ndarray:
    """``depth[H,W]`` metres -> uint16 ``value = round(depth * 256)`` (0 where depth <= 0)."""
    depth = np.asarray(depth, dtype=np.float64)
    enc = np.clip(np.round(depth * 256.0), 0, 65535)
    enc[~(depth > 0)] = 0
    return enc.astype(np.uint16)


def write_depth_png(path: str | Path, depth: np.ndarray) -> None:
    """Write ``depth[H,W]`` metres as a KITTI depth PNG (max 255.99 m)."""
    _imwrite(Path(path), encode_depth_png(depth))
