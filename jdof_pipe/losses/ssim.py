"""Per-pixel SSIM with a 3x3 mean window and reflection padding (as monodepth2 computes it)."""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor

C1 = 0.01 ** 2
C2 = 0.03 ** 2


def ssim(a: Tensor, b: Tensor) -> Tensor:
    """SSIM map of images in [0, 1]: ``(B, C, H, W)`` x2 -> ``(B, C, H, W)``, per channel, unclamped.

    Local statistics are 3x3 box means over the reflection-padded images;
    ``SSIM = (2 mu_a mu_b + C1)(2 s_ab + C2) / ((mu_a^2 + mu_b^2 + C1)(s_a^2 + s_b^2 + C2))``
    with ``C1 = 0.01^2``, ``C2 = 0.03^2``.
    """
    a = F.pad(a, (1, 1, 1, 1), mode="reflect")
    b = F.pad(b, (1, 1, 1, 1), mode="reflect")
    mu_a = F.avg_pool2d(a, 3, 1)
    mu_b = F.avg_pool2d(b, 3, 1)
    var_a = F.avg_pool2d(a * a, 3, 1) - mu_a * mu_a
    var_b = F.avg_pool2d(b * b, 3, 1) - mu_b * mu_b
    cov = F.avg_pool2d(a * b, 3, 1) - mu_a * mu_b
    num = (2 * mu_a * mu_b + C1) * (2 * cov + C2)
    den = (mu_a * mu_a + mu_b * mu_b + C1) * (var_a + var_b + C2)
    return num / den
