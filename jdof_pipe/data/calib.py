"""KITTI calibration text files and the camera matrices built from them.

A KITTI calib file holds one ``key: v1 v2 ...`` line per entry (raw ``calib_cam_to_cam.txt`` and
``calib_velo_to_cam.txt``, Flow 2015 ``calib_cam_to_cam/%06d.txt``). :func:`read_calib_file`
keeps the numeric entries only, each as a flat float64 array; text entries such as
``calib_time: 09-Jan-2012 13:57:47`` are left out of the result.

Sizes are ``(width, height)`` throughout, as in KITTI's ``S_rect_0c``; arrays are ``(H, W)``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jdof_pipe.errors import UserError

CAM_TO_CAM = "calib_cam_to_cam.txt"
VELO_TO_CAM = "calib_velo_to_cam.txt"
CAMERAS = (0, 1, 2, 3)


def read_calib_file(path: str | Path) -> dict[str, np.ndarray]:
    """Parse a KITTI ``key: numbers`` file to ``{key: float64 array (n,)}`` (text values left out)."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: calibration file not found")
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as exc:
        raise UserError(f"{path}: not a text calibration file ({exc})") from None
    out: dict[str, np.ndarray] = {}
    for lineno, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        key, sep, value = line.partition(":")
        key = key.strip()
        if not sep or not key:
            raise UserError(f"{path}:{lineno}: expected 'key: values', got {line[:60]!r}")
        try:
            out[key] = np.array([float(v) for v in value.split()], dtype=np.float64)
        except ValueError:
            continue  # a text value such as calib_time
    return out


def require(calib: dict[str, np.ndarray], key: str, path: str | Path, size: int) -> np.ndarray:
    """``calib[key]`` with exactly ``size`` numbers, else a UserError naming ``path`` and ``key``."""
    if key not in calib:
        raise UserError(f"{path}: missing calibration key {key!r} (or its value is not numeric)")
    value = calib[key]
    if value.size != size:
        raise UserError(f"{path}: calibration key {key!r} has {value.size} values, expected {size}")
    return value


def check_cam(cam: int) -> int:
    if cam not in CAMERAS:
        raise UserError(f"camera index must be one of {CAMERAS}, got {cam!r}")
    return int(cam)


def rect_projection(calib: dict[str, np.ndarray], path: str | Path, cam: int) -> np.ndarray:
    """``P_rect_0c`` as ``(3, 4)``: rectified camera-0 coordinates -> camera ``cam`` pixels."""
    return require(calib, f"P_rect_0{check_cam(cam)}", path, 12).reshape(3, 4)


def rect_size(calib: dict[str, np.ndarray], path: str | Path, cam: int) -> tuple[int, int]:
    """``S_rect_0c`` as integer ``(width, height)``."""
    key = f"S_rect_0{check_cam(cam)}"
    s = require(calib, key, path, 2)
    w, h = int(round(s[0])), int(round(s[1]))
    if w <= 0 or h <= 0 or not np.allclose(s, (w, h)):
        raise UserError(f"{path}: calibration key {key!r} is not a positive integer size: {s.tolist()}")
    return w, h


def velo_to_cam(calib_dir: str | Path) -> np.ndarray:
    """``[R|T]`` of ``calib_velo_to_cam.txt`` as ``(4, 4)``: velodyne -> unrectified camera 0."""
    path = Path(calib_dir) / VELO_TO_CAM
    calib = read_calib_file(path)
    m = np.eye(4)
    m[:3, :3] = require(calib, "R", path, 9).reshape(3, 3)
    m[:3, 3] = require(calib, "T", path, 3)
    return m


def velo_to_image(calib_dir: str | Path, cam: int = 2) -> tuple[np.ndarray, tuple[int, int]]:
    """``P_rect_0c · R_rect_00 · [R|T]_velo_to_cam`` as ``(3, 4)``, and ``S_rect_0c`` ``(w, h)``.

    The third row of the product is the depth of a point in rectified camera ``cam``.
    """
    path = Path(calib_dir) / CAM_TO_CAM
    calib = read_calib_file(path)
    r_rect = np.eye(4)
    r_rect[:3, :3] = require(calib, "R_rect_00", path, 9).reshape(3, 3)
    p = rect_projection(calib, path, cam) @ r_rect @ velo_to_cam(calib_dir)
    return p, rect_size(calib, path, cam)


def rect_intrinsics(calib_dir: str | Path, cam: int) -> tuple[np.ndarray, tuple[int, int]]:
    """K ``(3, 3)`` of rectified camera ``cam`` (the left 3x3 of ``P_rect_0c``) and its ``(w, h)``."""
    path = Path(calib_dir) / CAM_TO_CAM
    calib = read_calib_file(path)
    return rect_projection(calib, path, cam)[:, :3].copy(), rect_size(calib, path, cam)


def scale_intrinsics(K: np.ndarray, orig_size: tuple[int, int], size: tuple[int, int]) -> np.ndarray:
    """K ``(3, 3)`` of an image resized from ``orig_size`` to ``size`` (both ``(w, h)``).

    Pixel centres sit at integer coordinates and the resize is centre-aligned (``cv2.resize``,
    ``F.interpolate(align_corners=False)``): ``f' = f s`` and ``c' = (c + 0.5) s - 0.5``.
    """
    (w0, h0), (w1, h1) = orig_size, size
    if min(w0, h0, w1, h1) <= 0:
        raise UserError(f"image sizes must be positive, got {orig_size} -> {size}")
    sx, sy = w1 / w0, h1 / h0
    K = np.asarray(K, dtype=np.float64)
    out = K.copy()
    out[0, 0], out[0, 1] = K[0, 0] * sx, K[0, 1] * sx
    out[1, 1] = K[1, 1] * sy
    out[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
    out[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
    return out
