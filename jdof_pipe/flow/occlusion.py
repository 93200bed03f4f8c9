"""Forward-backward consistency occlusion mask (UnFlow, Meister et al. 2018).

A pixel p of frame t is occluded when its forward flow and the backward flow at its target
disagree: ``|f_fw(p) + f_bw(p + f_fw(p))|^2 > a1 (|f_fw(p)|^2 + |f_bw(p + f_fw(p))|^2) + a2``,
with UnFlow's ``a1 = 0.01`` and ``a2 = 0.5`` (px^2). ``f_bw`` is sampled bilinearly; a target
outside frame t+1 is not occluded by this test (the photometric loss drops it separately).
"""

from __future__ import annotations

import torch
from torch import Tensor

from jdof_pipe.geometry.warp import warp_by_flow

A1 = 0.01
A2 = 0.5


def fb_occlusion(flow_fw: Tensor, flow_bw: Tensor, a1: float = A1, a2: float = A2) -> Tensor:
    """flow_fw (t -> t+1), flow_bw (t+1 -> t): ``(B, 2, H, W)`` pixels -> occluded ``(B, 1, H, W)`` bool.

    No gradient flows through the mask (it only selects pixels).
    """
    with torch.no_grad():
        bw_at, _ = warp_by_flow(flow_bw, flow_fw)  # f_bw(p + f_fw(p))
        mismatch = (flow_fw + bw_at).pow(2).sum(dim=1, keepdim=True)
        bound = a1 * (flow_fw.pow(2).sum(dim=1, keepdim=True) + bw_at.pow(2).sum(dim=1, keepdim=True)) + a2
        return mismatch > bound
