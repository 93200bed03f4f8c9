"""Flow synthesis from region depths and poses, and the end-point-error loss L_flow."""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor

from jdof_pipe.geometry.flow import flow_from_depth_pose, resize_flow
from jdof_pipe.losses.regions import composite


def synthesize_flow(depth_t: Tensor, T_fwd: Tensor, K: Tensor, mask_t: Tensor,
                    sample_index: Tensor, batch_size: int) -> Tensor:
    """``O^_t = sum_r mask_r * (project(D_r, T_r, K) - p)``.

    depth_t ``(N, 1, H, W)``, T_fwd ``(N, 4, 4)`` (t -> t+1), K ``(N, 3, 3)``, mask_t
    ``(N, 1, H, W)``, sample_index ``(N,)`` -> flow ``(B, 2, H, W)`` t -> t+1 in pixels.
    """
    return composite(flow_from_depth_pose(depth_t, T_fwd, K), mask_t, sample_index, batch_size)


def epe_map(a: Tensor, b: Tensor, eps: float = 1e-12) -> Tensor:
    """End-point error ``|a - b|_2`` per pixel: ``(B, 2, H, W)`` x2 -> ``(B, 1, H, W)``.
    ``eps`` under the root keeps the gradient finite where a == b."""
    return ((a - b) ** 2).sum(dim=1, keepdim=True).add(eps).sqrt()


def flow_epe_loss(pred: Tensor, target: Tensor, valid: Tensor | None = None) -> Tensor:
    """``L_flow = mean |pred - target|_2`` over valid pixels (all when ``valid`` is None).

    pred, target ``(B, 2, H, W)``; valid ``(B, 1, H, W)`` bool/float -> scalar.
    """
    err = epe_map(pred, target)
    if valid is None:
        return err.mean()
    w = valid.to(err.dtype)
    return (err * w).sum() / w.sum().clamp(min=1.0)


def multiscale_flow_loss(preds: Sequence[Tensor], target: Tensor, valid: Tensor | None = None) -> Tensor:
    """Mean over scales of ``flow_epe_loss`` after bringing each ``(B, 2, h, w)`` prediction (in
    its own pixels) to the target's resolution with :func:`resize_flow`; target ``(B, 2, H, W)``."""
    size = tuple(target.shape[-2:])
    losses = [flow_epe_loss(resize_flow(p, size), target, valid) for p in preds]
    return torch.stack(losses).mean()
