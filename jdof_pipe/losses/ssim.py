"""Per-pixel SSIM with a 3x3 mean window and reflection padding (as monodepth2 computes it)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

C1 = 0.01 ** 2
C2 = 0.03 ** 2


def _box3(x: Tensor) -> Tensor:
    """3x3 box mean of a padded ``(..., H + 2, W + 2)`` tensor -> ``(..., H, W)``, as two separable
    sums of shifted slices (``avg_pool2d(x, 3, 1)`` up to float rounding; docs/PERFORMANCE.md)."""
    rows = x[..., :, :-2] + x[..., :, 1:-1] + x[..., :, 2:]
    return (rows[..., :-2, :] + rows[..., 1:-1, :] + rows[..., 2:, :]) * (1.0 / 9.0)


def ssim(a: Tensor, b: Tensor) -> Tensor:
    """SSIM map of images in [0, 1]: ``(B, C, H, W)`` x2 -> ``(B, C, H, W)``, per channel, unclamped.

    Local statistics are 3x3 box means over the reflection-padded images;
    ``SSIM = (2 mu_a mu_b + C1)(2 s_ab + C2) / ((mu_a^2 + mu_b^2 + C1)(s_a^2 + s_b^2 + C2))``
    with ``C1 = 0.01^2``, ``C2 = 0.03^2``. The five local means are taken in one pass over the
    stacked ``a, b, a^2, b^2, ab`` (reflection padding commutes with the products).
    """
    c = a.shape[1]
    a = F.pad(a.contiguous(), (1, 1, 1, 1), mode="reflect")
    b = F.pad(b.contiguous(), (1, 1, 1, 1), mode="reflect")
    mu_a, mu_b, aa, bb, ab = _box3(torch.cat((a, b, a * a, b * b, a * b), dim=1)).split(c, dim=1)
    var_a = aa - mu_a * mu_a
    var_b = bb - mu_b * mu_b
    cov = ab - mu_a * mu_b
    num = (2 * mu_a * mu_b + C1) * (2 * cov + C2)
    den = (mu_a * mu_a + mu_b * mu_b + C1) * (var_a + var_b + C2)
    return num / den
