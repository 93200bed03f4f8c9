"""Depth and error maps as colour images (OpenCV colour maps; invalid pixels in a fixed colour).

Depth is shown as disparity (1 / depth, near = bright) with the ``magma`` map, normalised to the
95th percentile of the valid disparities, as monodepth2's pictures are; error maps go from 0
(dark) to ``vmax`` (bright) with ``inferno``.
"""

from __future__ import annotations

import cv2
import numpy as np

INVALID = (40, 40, 40)


def colorize(values: np.ndarray, vmin: float, vmax: float, cmap: int = cv2.COLORMAP_MAGMA,
             valid: np.ndarray | None = None, invalid_color: tuple[int, int, int] = INVALID) -> np.ndarray:
    """``values (H, W)`` -> ``(H, W, 3)`` uint8 RGB: ``(v - vmin) / (vmax - vmin)`` through ``cmap``.

    Pixels outside ``valid`` (default: the finite values) get ``invalid_color``.
    """
    v = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(v) if valid is None else (np.asarray(valid, dtype=bool) & np.isfinite(v))
    span = vmax - vmin if vmax > vmin else 1.0
    t = np.clip((np.where(ok, v, vmin) - vmin) / span, 0.0, 1.0)
    rgb = cv2.cvtColor(cv2.applyColorMap((t * 255).round().astype(np.uint8), cmap), cv2.COLOR_BGR2RGB)
    rgb[~ok] = invalid_color
    return rgb


def depth_to_rgb(depth: np.ndarray, valid: np.ndarray | None = None, percentile: float = 95.0) -> np.ndarray:
    """``depth (H, W)`` metres -> RGB of its disparity (magma, near bright); ``depth <= 0`` is invalid."""
    d = np.asarray(depth, dtype=np.float64)
    ok = np.isfinite(d) & (d > 0)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    disp = np.zeros_like(d)
    disp[ok] = 1.0 / d[ok]
    vmax = float(np.percentile(disp[ok], percentile)) if ok.any() else 1.0
    return colorize(disp, 0.0, vmax, cv2.COLORMAP_MAGMA, ok)


def error_to_rgb(error: np.ndarray, vmax: float, valid: np.ndarray | None = None) -> np.ndarray:
    """``error (H, W)`` (NaN = no GT) -> RGB, 0 dark to ``vmax`` bright (inferno)."""
    return colorize(error, 0.0, vmax, cv2.COLORMAP_INFERNO, valid)


def dilate_sparse(rgb: np.ndarray, valid: np.ndarray, size: int = 3) -> np.ndarray:
    """Grow each valid pixel of a sparse map (velodyne GT) to ``size x size`` so it shows when scaled down."""
    kernel = np.ones((size, size), np.uint8)
    grown = cv2.dilate(rgb, kernel)
    mask = cv2.dilate(valid.astype(np.uint8), kernel) > 0
    out = rgb.copy()
    out[mask & ~valid] = grown[mask & ~valid]
    return out
