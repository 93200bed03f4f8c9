"""Pinhole camera: pixel grids, back-projection, projection and intrinsics scaling.

Conventions (DESIGN §4): camera x right, y down, z forward; pixel ``(u, v)`` = (column, row), and the
centre of pixel ``(u, v)`` sits at the continuous coordinate ``x = u, y = v`` (so the image spans
``[-0.5, W - 0.5]``). Intrinsics ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` use that convention.
"""

from __future__ import annotations

import torch
from torch import Tensor


def pixel_grid(height: int, width: int, *, device: torch.device | None = None,
               dtype: torch.dtype = torch.float32) -> Tensor:
    """Pixel centre coordinates, ``(2, H, W)``: channel 0 = u (column), channel 1 = v (row)."""
    v, u = torch.meshgrid(torch.arange(height, device=device, dtype=dtype),
                          torch.arange(width, device=device, dtype=dtype), indexing="ij")
    return torch.stack((u, v), dim=0)


def backproject(depth: Tensor, K: Tensor) -> Tensor:
    """Lift every pixel to a 3D point in its camera frame.

    depth: ``(B, 1, H, W)`` z in metres; K: ``(B, 3, 3)``. Returns points ``(B, 3, H, W)`` with
    ``X = (u - cx) Z / fx + ...`` solved exactly through ``K^-1 [u, v, 1]^T * Z``.
    """
    b, _, h, w = depth.shape
    grid = pixel_grid(h, w, device=depth.device, dtype=depth.dtype)
    ones = torch.ones_like(grid[:1])
    homo = torch.cat((grid, ones), dim=0).reshape(1, 3, h * w)          # (1, 3, HW)
    rays = torch.linalg.inv(K.to(depth.dtype)) @ homo                    # (B, 3, HW)
    return rays.reshape(b, 3, h, w) * depth


def transform_points(points: Tensor, T: Tensor) -> Tensor:
    """Apply a rigid transform: points ``(B, 3, H, W)``, T ``(B, 4, 4)`` -> ``(B, 3, H, W)``."""
    b, _, h, w = points.shape
    flat = points.reshape(b, 3, h * w)
    T = T.to(points.dtype)
    out = T[:, :3, :3] @ flat + T[:, :3, 3:4]
    return out.reshape(b, 3, h, w)


def project(points: Tensor, K: Tensor, eps: float = 1e-6) -> tuple[Tensor, Tensor]:
    """Perspective projection of camera-frame points.

    points: ``(B, 3, H, W)``; K: ``(B, 3, 3)``. Returns ``(pix, z)``: pixel coordinates
    ``(B, 2, H, W)`` (channel 0 = u) and depth ``(B, 1, H, W)``. ``z`` is clamped to ``eps`` for the
    division only; callers use the returned (unclamped) ``z`` to tell points behind the camera.
    """
    b, _, h, w = points.shape
    flat = K.to(points.dtype) @ points.reshape(b, 3, h * w)             # (B, 3, HW)
    z = flat[:, 2:3]
    pix = flat[:, :2] / z.clamp(min=eps)
    return pix.reshape(b, 2, h, w), points[:, 2:3]


def scale_intrinsics(K: Tensor, sx: float, sy: float) -> Tensor:
    """Intrinsics after resizing the image by ``(sx, sy)`` with the pixel-centre convention.

    A pixel centre u maps to ``sx (u + 0.5) - 0.5`` (what ``cv2.resize`` and ``interpolate(...,
    align_corners=False)`` do), so ``fx' = sx fx`` and ``cx' = sx (cx + 0.5) - 0.5``.
    K: ``(..., 3, 3)``; returns the same shape.
    """
    out = K.clone()
    out[..., 0, 0] = K[..., 0, 0] * sx
    out[..., 0, 2] = sx * (K[..., 0, 2] + 0.5) - 0.5
    out[..., 1, 1] = K[..., 1, 1] * sy
    out[..., 1, 2] = sy * (K[..., 1, 2] + 0.5) - 0.5
    return out
