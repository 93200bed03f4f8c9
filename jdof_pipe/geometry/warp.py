"""Bilinear inverse warping by depth + pose or by flow, with a validity mask.

Sampling uses ``grid_sample(align_corners=True)`` with pixel centre u at normalised
``x = 2 u / (W - 1) - 1``: with that pair of conventions pixel u sits exactly at x = u (DESIGN §4),
so sampling at the integer grid returns the image unchanged. A sample is *valid* when its
location lies inside ``[0, W-1] x [0, H-1]`` (so bilinear taps never leave the image) and, for
depth warps, the point is in front of the target camera. Invalid samples hold border values.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from jdof_pipe.geometry.camera import pixel_grid
from jdof_pipe.geometry.flow import project_depth


def sample_at(image: Tensor, pix: Tensor) -> tuple[Tensor, Tensor]:
    """Bilinearly sample ``image (B, C, H, W)`` at pixel coordinates ``pix (B, 2, H', W')``.

    Returns ``(sampled (B, C, H', W'), valid (B, 1, H', W') bool)``.
    """
    h, w = image.shape[-2:]
    u, v = pix[:, 0], pix[:, 1]
    gx = 2.0 * u / max(w - 1, 1) - 1.0
    gy = 2.0 * v / max(h - 1, 1) - 1.0
    grid = torch.stack((gx, gy), dim=-1)
    out = F.grid_sample(image, grid.to(image.dtype), mode="bilinear", padding_mode="border",
                        align_corners=True)
    valid = (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    return out, valid.unsqueeze(1)


def warp_by_depth_pose(source: Tensor, depth: Tensor, T: Tensor, K: Tensor) -> tuple[Tensor, Tensor]:
    """Synthesise the target view from ``source`` (frame t+1) given target depth and pose.

    source: ``(B, C, H, W)`` image of frame t+1; depth: ``(B, 1, H, W)`` of frame t (the target);
    T: ``(B, 4, 4)`` camera t -> camera t+1; K: ``(B, 3, 3)``. Returns ``(I_{t+1->t}, valid)``:
    ``(B, C, H, W)`` and ``(B, 1, H, W)`` bool (inside the source view and in front of it).
    """
    pix, z = project_depth(depth, T, K)
    out, valid = sample_at(source, pix)
    return out, valid & (z > 1e-6)


def warp_by_flow(source: Tensor, flow: Tensor) -> tuple[Tensor, Tensor]:
    """Sample ``source (B, C, H, W)`` (frame t+1) at ``p + flow``; flow ``(B, 2, H, W)`` t -> t+1.

    Returns ``(warped (B, C, H, W), valid (B, 1, H, W) bool)``.
    """
    h, w = flow.shape[-2:]
    pix = pixel_grid(h, w, device=flow.device, dtype=flow.dtype) + flow
    return sample_at(source, pix)
