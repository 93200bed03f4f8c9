"""FlowNet: a U-Net on two stacked frames predicting multi-scale optical flow t -> t+1."""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn as nn
from torch import Tensor

from jdof_pipe.models.blocks import conv3x3
from jdof_pipe.models.unet import UNet


class FlowNet(nn.Module):
    """``forward(pair (B, 6, H, W))`` with channels [frame t, frame t+1] in [0, 1] -> flows finest
    first: ``[(B, 2, H, W), (B, 2, H/2, W/2), ...]`` (``num_scales`` of them).

    Units: the flow at scale s is in pixels *of that scale's resolution* (channel 0 = u), as a
    FlowNet's multi-scale outputs; ``jdof_pipe.geometry.resize_flow`` brings any of them to full
    resolution and full-resolution pixels. The heads start near zero so the initial flow is ~0.

    Each head predicts the flow in units of ``OUTPUT_SCALE`` pixels (FlowNet's ``div_flow``
    convention). Adam moves a weight by about lr per step whatever its gradient's size, so with unit
    heads a 10 px flow sat ~100 steps away at lr 1e-3 and the FlowNet could not follow its moving
    L_flow target in a few-minute run (issue 6: that loss term rose); the head init is divided by
    the same factor, so the initial flow is what it was.
    """

    OUTPUT_SCALE = 10.0

    def __init__(self, widths: Sequence[int], num_scales: int = 4) -> None:
        super().__init__()
        if len(widths) - 1 < num_scales:
            raise ValueError(f"{len(widths)} U-Net levels give at most {len(widths) - 1} scales")
        self.num_scales = num_scales
        self.unet = UNet(6, widths)
        self.heads = nn.ModuleList(conv3x3(widths[s], 2) for s in range(num_scales))
        with torch.no_grad():
            for head in self.heads:
                head.weight.mul_(0.1 / self.OUTPUT_SCALE)
                head.bias.zero_()

    def forward(self, pair: Tensor) -> list[Tensor]:
        feats = self.unet((pair - 0.45) / 0.225)
        return [self.OUTPUT_SCALE * head(feats[s]) for s, head in enumerate(self.heads)]
