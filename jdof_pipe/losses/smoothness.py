"""Edge-aware first-order smoothness (monodepth2's form)."""

from __future__ import annotations

import torch
from torch import Tensor


def edge_aware_smoothness(x: Tensor, image: Tensor) -> Tensor:
    """``mean |dx x| exp(-mean_c |dx I|) + mean |dy x| exp(-mean_c |dy I|)``.

    x: ``(B, C, H, W)`` (disparity or flow, channels averaged), image ``(B, 3, H, W)`` at the same
    resolution -> scalar. Differences are forward differences between neighbouring pixels.
    """
    dx = (x[..., :, 1:] - x[..., :, :-1]).abs().mean(dim=1, keepdim=True)
    dy = (x[..., 1:, :] - x[..., :-1, :]).abs().mean(dim=1, keepdim=True)
    ix = (image[..., :, 1:] - image[..., :, :-1]).abs().mean(dim=1, keepdim=True)
    iy = (image[..., 1:, :] - image[..., :-1, :]).abs().mean(dim=1, keepdim=True)
    return (dx * torch.exp(-ix)).mean() + (dy * torch.exp(-iy)).mean()


def disparity_smoothness(disp: Tensor, image: Tensor) -> Tensor:
    """Edge-aware smoothness of mean-normalised disparity ``disp / mean(disp)`` per image.

    disp ``(B, 1, H, W)``, image ``(B, 3, H, W)`` -> scalar (scale-invariant in disp).
    """
    norm = disp / (disp.mean(dim=(2, 3), keepdim=True) + 1e-7)
    return edge_aware_smoothness(norm, image)
