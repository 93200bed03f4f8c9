"""Rigid optical flow from depth and pose, and flow resizing between scales."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from jdof_pipe.geometry.camera import backproject, pixel_grid, project, transform_points


def project_depth(depth: Tensor, T: Tensor, K: Tensor) -> tuple[Tensor, Tensor]:
    """Where each pixel of frame t lands in frame t+1.

    depth: ``(B, 1, H, W)`` of frame t; T: ``(B, 4, 4)`` camera t -> camera t+1; K: ``(B, 3, 3)``.
    Returns ``(pix, z)``: pixel coordinates in t+1 ``(B, 2, H, W)`` and the point's depth in
    camera t+1 ``(B, 1, H, W)`` (``<= 0`` means behind the camera).
    """
    points = transform_points(backproject(depth, K), T)
    return project(points, K)


def flow_from_depth_pose(depth: Tensor, T: Tensor, K: Tensor) -> Tensor:
    """Rigid flow t -> t+1: ``flow[:, :, v, u] = project(depth, T, K)[v, u] - (u, v)``.

    depth ``(B, 1, H, W)``, T ``(B, 4, 4)`` (t -> t+1), K ``(B, 3, 3)`` -> flow ``(B, 2, H, W)``,
    channel 0 = u, in pixels.
    """
    pix, _ = project_depth(depth, T, K)
    h, w = depth.shape[-2:]
    return pix - pixel_grid(h, w, device=depth.device, dtype=pix.dtype)


def resize_flow(flow: Tensor, size: tuple[int, int], mode: str = "bilinear") -> Tensor:
    """Resample a flow field to ``size = (H, W)`` and rescale its vectors to the new pixel units.

    flow: ``(B, 2, h, w)`` in pixels of its own resolution -> ``(B, 2, H, W)`` in pixels of the new
    one (u scaled by W / w, v by H / h).
    """
    h, w = flow.shape[-2:]
    if (h, w) == tuple(size):
        return flow
    out = F.interpolate(flow, size=size, mode=mode, align_corners=False)
    scale = torch.tensor([size[1] / w, size[0] / h], dtype=flow.dtype, device=flow.device)
    return out * scale.view(1, 2, 1, 1)
