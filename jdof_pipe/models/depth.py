"""DepthNet: a U-Net predicting sigmoid disparity at several scales, and monodepth2's disp_to_depth."""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn as nn
from torch import Tensor

from jdof_pipe.models.blocks import conv3x3
from jdof_pipe.models.unet import UNet


def disp_to_depth(disp: Tensor, min_depth: float, max_depth: float) -> tuple[Tensor, Tensor]:
    """Monodepth2's mapping of a sigmoid output to depth.

    ``scaled = 1/max_depth + (1/min_depth - 1/max_depth) * disp``; ``depth = 1 / scaled``.
    disp: any shape, in [0, 1]; returns ``(scaled_disp, depth)`` of the same shape.
    """
    min_disp = 1.0 / max_depth
    max_disp = 1.0 / min_depth
    scaled = min_disp + (max_disp - min_disp) * disp
    return scaled, 1.0 / scaled


class DepthNet(nn.Module):
    """``forward(image (B, 3, H, W) in [0, 1])`` -> disparities finest first:
    ``[(B, 1, H, W), (B, 1, H/2, W/2), ...]``, ``num_scales`` of them, each a sigmoid in (0, 1).
    """

    def __init__(self, widths: Sequence[int], num_scales: int = 4) -> None:
        super().__init__()
        if len(widths) - 1 < num_scales:
            raise ValueError(f"{len(widths)} U-Net levels give at most {len(widths) - 1} scales")
        self.num_scales = num_scales
        self.unet = UNet(3, widths)
        self.heads = nn.ModuleList(conv3x3(widths[s], 1) for s in range(num_scales))

    def forward(self, image: Tensor) -> list[Tensor]:
        feats = self.unet((image - 0.45) / 0.225)
        return [torch.sigmoid(head(feats[s])) for s, head in enumerate(self.heads)]
