"""The self-supervised FlowNet warm-up objective: occlusion-masked L_pe + edge-aware smoothness.

Both directions are used: FlowNet(t, t+1) gives ``f_fw`` and FlowNet(t+1, t) gives ``f_bw``; each
direction's photometric error ``L_pe(I_t, I_t+1 warped by f_fw)`` (resp. ``(I_t+1, I_t warped by
f_bw)``, alpha = 0.45, DESIGN §1) is averaged over the pixels that land inside the other frame and
pass the forward-backward test (:func:`jdof_pipe.flow.occlusion.fb_occlusion`).

Multi-scale as FlowNet / UnFlow: the terms of output scale s are taken at that scale's own
resolution, against the frames area-downsampled to it, with the flow in that scale's pixels, so
a coarse head sees a large motion as a small one (a wider basin for the photometric loss). On the
synthetic demo this beat monodepth2's choice (every scale upsampled to full resolution): EPE
7.1 vs 8.2 px after 200 steps. The smoothness term is weighted by ``1 / 2**s``; the total is the
mean over scales of ``photometric_s + smoothness_weight * smoothness_s``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

from jdof_pipe.flow.occlusion import A1, A2, fb_occlusion
from jdof_pipe.geometry.warp import warp_by_flow
from jdof_pipe.losses.photometric import ALPHA, masked_mean, photometric_error
from jdof_pipe.losses.smoothness import edge_aware_smoothness


MAX_OCCLUDED = 0.5


def _trusted(occluded: Tensor, max_fraction: float) -> Tensor:
    """``(B, 1, H, W)`` bool with the images whose occluded fraction exceeds ``max_fraction`` cleared."""
    keep = occluded.flatten(1).float().mean(dim=1) <= max_fraction
    return occluded & keep.view(-1, 1, 1, 1)


@dataclass
class WarmupLoss:
    """``total`` (scalar, differentiable) and its detached parts, means over scales and directions:
    ``photometric``, ``smoothness`` (unweighted), ``occluded`` (fraction of pixels masked as
    occluded at the finest scale)."""

    total: Tensor
    photometric: float
    smoothness: float
    occluded: float


def masked_photometric(target: Tensor, source: Tensor, flow: Tensor, occluded: Tensor,
                       alpha: float = ALPHA) -> Tensor:
    """Mean ``L_pe(target, source warped by flow)`` over visible pixels.

    target, source ``(B, 3, H, W)``; flow ``(B, 2, H, W)`` target -> source; occluded
    ``(B, 1, H, W)`` bool -> scalar (mean over the batch of per-image masked means).
    """
    warped, inside = warp_by_flow(source, flow)
    weight = (inside & ~occluded).to(flow.dtype)
    return masked_mean(photometric_error(target, warped, alpha), weight).mean()


def warmup_loss(flows_fw: Sequence[Tensor], flows_bw: Sequence[Tensor], frames_t: Tensor, frames_t1: Tensor,
                smoothness_weight: float, alpha: float = ALPHA, a1: float = A1, a2: float = A2,
                mask_occlusions: bool = True, max_occluded: float = MAX_OCCLUDED) -> WarmupLoss:
    """flows_fw / flows_bw: per scale, finest first, ``(B, 2, H/2**s, W/2**s)`` in pixels of that
    scale (FlowNet(t, t+1) and FlowNet(t+1, t)); frames ``(B, 3, H, W)`` in [0, 1] at the finest
    scale's resolution.

    ``mask_occlusions=False`` keeps every in-image pixel (``occluded`` is still measured). An image
    whose mask covers more than ``max_occluded`` of its pixels is left unmasked: a net that gives
    nearly equal flows for both orders (any net early on) fails the test everywhere, and a fully
    masked image would give no photometric gradient, trapping the net there."""
    photo, smooth, terms = [], [], []
    occluded = 0.0
    for s, (fw, bw) in enumerate(zip(flows_fw, flows_bw)):
        img_t, img_t1 = (f if f.shape[-2:] == fw.shape[-2:] else F.interpolate(f, size=fw.shape[-2:], mode="area")
                         for f in (frames_t, frames_t1))
        occ_fw, occ_bw = fb_occlusion(fw, bw, a1, a2), fb_occlusion(bw, fw, a1, a2)
        if s == 0:
            occluded = 0.5 * float(occ_fw.float().mean() + occ_bw.float().mean())
        if mask_occlusions:
            occ_fw, occ_bw = _trusted(occ_fw, max_occluded), _trusted(occ_bw, max_occluded)
        else:
            occ_fw = occ_bw = torch.zeros_like(occ_fw)
        p = 0.5 * (masked_photometric(img_t, img_t1, fw, occ_fw, alpha)
                   + masked_photometric(img_t1, img_t, bw, occ_bw, alpha))
        sm = 0.5 * (edge_aware_smoothness(fw, img_t) + edge_aware_smoothness(bw, img_t1)) / 2 ** s
        photo.append(p.detach())
        smooth.append(sm.detach())
        terms.append(p + smoothness_weight * sm)
    return WarmupLoss(total=torch.stack(terms).mean(), photometric=float(torch.stack(photo).mean()),
                      smoothness=float(torch.stack(smooth).mean()), occluded=occluded)
