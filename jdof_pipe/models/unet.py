"""A standard U-Net (Ronneberger et al.) returning its decoder features at every scale."""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor

from jdof_pipe.models.blocks import DoubleConv, UpConv


class UNet(nn.Module):
    """Encoder levels ``widths[i]`` at resolution ``1 / 2**i`` (max-pool between levels); the
    decoder goes back up with skip connections.

    ``forward(x (B, in_ch, H, W))`` returns decoder features finest first:
    ``[(B, widths[0], H, W), (B, widths[1], H/2, W/2), ..., (B, widths[L-2], ...)]``.
    Any H, W >= 2**L work (upsampling targets the skip's size; reflection padding needs >= 2 px
    at the coarsest level); multiples of ``2**(L-1)`` avoid rounding.
    """

    def __init__(self, in_channels: int, widths: Sequence[int]) -> None:
        super().__init__()
        widths = list(widths)
        if len(widths) < 2:
            raise ValueError("a U-Net needs at least two levels")
        self.widths = widths
        self.down = nn.ModuleList()
        cin = in_channels
        for w in widths:
            self.down.append(DoubleConv(cin, w))
            cin = w
        self.up = nn.ModuleList(UpConv(widths[i + 1], widths[i]) for i in range(len(widths) - 1))
        self.merge = nn.ModuleList(DoubleConv(2 * widths[i], widths[i]) for i in range(len(widths) - 1))

    def forward(self, x: Tensor) -> list[Tensor]:
        skips: list[Tensor] = []
        for i, stage in enumerate(self.down):
            if i > 0:
                x = F.max_pool2d(x, kernel_size=2)
            x = stage(x)
            skips.append(x)
        outs: list[Tensor] = []
        for i in range(len(self.widths) - 2, -1, -1):
            skip = skips[i]
            x = self.up[i](x, size=skip.shape[-2:])
            x = self.merge[i](torch.cat((x, skip), dim=1))
            outs.append(x)
        return outs[::-1]
