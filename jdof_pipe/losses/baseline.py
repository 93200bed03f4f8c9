"""Monodepth2 baseline terms: its reprojection error, per-pixel minimum and auto-masking.

For the paper's ablation row "Monodepth2" (and a reference trainer). Unlike the paper's L_pe,
monodepth2 halves (1 - SSIM) and clamps it to [0, 1]: ``0.85 (1 - SSIM)/2 + 0.15 |a - b|``.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor

from jdof_pipe.losses.smoothness import disparity_smoothness
from jdof_pipe.losses.ssim import ssim


def md2_reprojection_error(pred: Tensor, target: Tensor) -> Tensor:
    """``0.85 clamp((1 - SSIM)/2, 0, 1) + 0.15 |pred - target|``, channel means:
    ``(B, 3, H, W)`` x2 -> ``(B, 1, H, W)``."""
    l1 = (pred - target).abs().mean(dim=1, keepdim=True)
    s = ((1.0 - ssim(pred, target)) / 2.0).clamp(0.0, 1.0).mean(dim=1, keepdim=True)
    return 0.85 * s + 0.15 * l1


def min_reprojection_loss(target: Tensor, warped: Sequence[Tensor], sources: Sequence[Tensor] | None = None,
                          generator: torch.Generator | None = None,
                          weight: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """Per-pixel minimum reprojection with auto-masking (monodepth2).

    target ``(B, 3, H, W)`` = frame t; warped: the source frames (t-1, t+1) warped into t, each
    ``(B, 3, H, W)``; sources: the unwarped source frames for auto-masking (None disables it).
    The identity errors get ``1e-5 * N(0, 1)`` noise to break ties, as monodepth2. The loss is the
    mean over pixels of the minimum over all candidates; returns ``(loss, automask (B, 1, H, W))``
    where automask is True where a warped source wins over every identity error. ``weight``
    ``(B, 1, H, W)``: a weighted mean over pixels instead (e.g. only the static region's).
    """
    reproj = torch.cat([md2_reprojection_error(w, target) for w in warped], dim=1)
    if sources:
        ident = torch.cat([md2_reprojection_error(s, target) for s in sources], dim=1)
        noise = torch.randn(ident.shape, generator=generator, dtype=ident.dtype, device=ident.device)
        ident = ident + 1e-5 * noise
        combined = torch.cat((ident, reproj), dim=1)
        best, idx = combined.min(dim=1, keepdim=True)
        mask = idx >= ident.shape[1]
    else:
        best, _ = reproj.min(dim=1, keepdim=True)
        mask = torch.ones_like(best, dtype=torch.bool)
    if weight is None:
        return best.mean(), mask
    return (best * weight).sum() / weight.sum().clamp(min=1.0), mask


def md2_scale_loss(target: Tensor, warped: Sequence[Tensor], sources: Sequence[Tensor] | None,
                   disp: Tensor, image: Tensor, scale: int, smoothness_weight: float = 1e-3,
                   generator: torch.Generator | None = None, weight: Tensor | None = None) -> Tensor:
    """One scale of monodepth2's loss: min reprojection + ``smoothness_weight / 2**scale`` times
    the edge-aware smoothness of ``disp (B, 1, h, w)`` against ``image (B, 3, h, w)`` at scale s."""
    reproj, _ = min_reprojection_loss(target, warped, sources, generator, weight)
    return reproj + smoothness_weight / (2 ** scale) * disparity_smoothness(disp, image)
