"""Convolution building blocks shared by the U-Nets (reflection padding, ELU, as monodepth2)."""

from __future__ import annotations

import torch.nn as nn
import torch.nn.functional as F
from torch import Tensor


def conv3x3(cin: int, cout: int) -> nn.Conv2d:
    """3x3 convolution with reflection padding (keeps H, W)."""
    return nn.Conv2d(cin, cout, kernel_size=3, padding=1, padding_mode="reflect")


def he_init(conv: nn.Conv2d, mode: str = "fan_in") -> nn.Conv2d:
    """He (Kaiming) normal weights, zero bias, for a conv followed by ELU / ReLU; returns ``conv``.

    PyTorch's default conv init (variance 1 / (3 fan_in)) shrinks the signal by about 1.7x per
    layer: in the demo DepthNet's 18-conv U-Net the bottleneck features had std 0.035 for an input
    std of 0.76, the initial disparity was constant to 1 % and depth did not learn in 100 steps
    even with ground-truth poses. With He init the features keep their scale and it learns."""
    nn.init.kaiming_normal_(conv.weight, mode=mode, nonlinearity="relu")
    if conv.bias is not None:
        nn.init.zeros_(conv.bias)
    return conv


class ConvBlock(nn.Module):
    """conv3x3 + ELU: ``(B, cin, H, W) -> (B, cout, H, W)``; He-initialised (:func:`he_init`)."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.conv = he_init(conv3x3(cin, cout))

    def forward(self, x: Tensor) -> Tensor:
        return F.elu(self.conv(x))


class DoubleConv(nn.Module):
    """The U-Net stage: two ConvBlocks, ``(B, cin, H, W) -> (B, cout, H, W)``."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.conv1 = ConvBlock(cin, cout)
        self.conv2 = ConvBlock(cout, cout)

    def forward(self, x: Tensor) -> Tensor:
        return self.conv2(self.conv1(x))


class UpConv(nn.Module):
    """Nearest x2 upsampling to the skip's size then a ConvBlock: ``(B, cin, h, w) -> (B, cout, H, W)``."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.conv = ConvBlock(cin, cout)

    def forward(self, x: Tensor, size: tuple[int, int]) -> Tensor:
        return self.conv(F.interpolate(x, size=size, mode="nearest"))
