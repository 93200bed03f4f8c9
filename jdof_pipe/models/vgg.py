"""VGG-16 convolutional features laid out exactly as torchvision's ``vgg16().features``.

Module indices (hence parameter names ``features.0.weight`` ... ``features.28.bias``) match
torchvision, so a torchvision ``vgg16-*.pth`` state_dict's ``features.*`` entries load by name.
Widths are configurable for small demo nets; only the default widths match ImageNet weights.
"""

from __future__ import annotations

from typing import Sequence

import torch.nn as nn
from torch import Tensor

from jdof_pipe.models.blocks import he_init

VGG16_WIDTHS: tuple[int, ...] = (64, 128, 256, 512, 512)
VGG16_CONVS_PER_BLOCK: tuple[int, ...] = (2, 2, 3, 3, 3)


class VGG16Features(nn.Module):
    """``forward(x (B, in_ch, H, W))`` -> ``(B, widths[-1], H/32, W/32)`` (five 2x2 max-pools).
    Convs start He-initialised (fan_out, as torchvision's VGG) when no ImageNet weights are loaded."""

    def __init__(self, in_channels: int = 3, widths: Sequence[int] = VGG16_WIDTHS) -> None:
        super().__init__()
        if len(widths) != len(VGG16_CONVS_PER_BLOCK):
            raise ValueError(f"VGG-16 has {len(VGG16_CONVS_PER_BLOCK)} blocks, got {len(widths)} widths")
        layers: list[nn.Module] = []
        cin = in_channels
        for width, convs in zip(widths, VGG16_CONVS_PER_BLOCK):
            for _ in range(convs):
                conv = he_init(nn.Conv2d(cin, width, kernel_size=3, padding=1), mode="fan_out")  # as torchvision
                layers += [conv, nn.ReLU(inplace=True)]
                cin = width
            layers.append(nn.MaxPool2d(kernel_size=2, stride=2))
        self.features = nn.Sequential(*layers)
        self.out_channels = cin

    def forward(self, x: Tensor) -> Tensor:
        return self.features(x)
