"""The paper's photometric error L_pe and the masked bilateral per-region loss L_ph,r."""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor

from jdof_pipe.geometry.warp import warp_by_depth_pose, warp_by_flow
from jdof_pipe.losses.ssim import ssim

ALPHA = 0.45


def photometric_error(a: Tensor, b: Tensor, alpha: float = ALPHA) -> Tensor:
    """``L_pe = alpha (1 - SSIM(a, b)) + (1 - 2 alpha) |a - b|``, averaged over channels.

    a, b: ``(B, C, H, W)`` -> ``(B, 1, H, W)``. SSIM is not halved (paper eq. for L_pe, DESIGN §1).
    """
    s = (alpha * (1.0 - ssim(a, b))).mean(dim=1, keepdim=True)
    l1 = (a - b).abs().mean(dim=1, keepdim=True)
    return s + (1.0 - 2.0 * alpha) * l1


def masked_mean(values: Tensor, weight: Tensor) -> Tensor:
    """Per-item weighted mean: values, weight ``(N, 1, H, W)`` -> ``(N,)`` (0 where weight sums to 0)."""
    num = (values * weight).flatten(1).sum(dim=1)
    den = weight.flatten(1).sum(dim=1)
    return num / den.clamp(min=1.0)


@dataclass(frozen=True)
class WarpErrors:
    """Per item, all ``(N, 1, H, W)``: ``err_t`` = L_pe(I_t, I_t+1->t) and ``err_t1`` = L_pe(I_t+1,
    I_t->t+1), and the weights each is averaged with, ``w_t`` / ``w_t1`` (the region's mask times
    the warp's validity)."""

    err_t: Tensor
    err_t1: Tensor
    w_t: Tensor
    w_t1: Tensor


def bilateral_errors(frames_t: Tensor, frames_t1: Tensor, depth_t: Tensor, depth_t1: Tensor,
                     T_fwd: Tensor, T_bwd: Tensor, K: Tensor, mask_t: Tensor, mask_t1: Tensor,
                     alpha: float = ALPHA) -> WarpErrors:
    """Both directions' photometric error maps of every region item (inputs as
    :func:`region_photometric_loss`)."""
    warped_bwd, valid_bwd = warp_by_depth_pose(frames_t1, depth_t, T_fwd, K)     # I_{t+1 -> t}
    warped_fwd, valid_fwd = warp_by_depth_pose(frames_t, depth_t1, T_bwd, K)     # I_{t -> t+1}
    return WarpErrors(err_t=photometric_error(frames_t, warped_bwd, alpha),
                      err_t1=photometric_error(frames_t1, warped_fwd, alpha),
                      w_t=mask_t * valid_bwd, w_t1=mask_t1 * valid_fwd)


def bilateral_loss(e: WarpErrors, identity: Tensor | None = None) -> Tensor:
    """``(N,)``: the mean of each direction's error over its weights, summed; with ``identity``
    (the unwarped error ``(N, 1, H, W)``, no gradient) monodepth2's auto-mask: a pixel counts only
    where its warped error is below the unwarped one."""
    w_t, w_t1 = e.w_t, e.w_t1
    if identity is not None:
        w_t = w_t * (e.err_t.detach() < identity).to(w_t.dtype)
        w_t1 = w_t1 * (e.err_t1.detach() < identity).to(w_t1.dtype)
    return masked_mean(e.err_t, w_t) + masked_mean(e.err_t1, w_t1)


def region_photometric_loss(frames_t: Tensor, frames_t1: Tensor, depth_t: Tensor, depth_t1: Tensor,
                            T_fwd: Tensor, T_bwd: Tensor, K: Tensor, mask_t: Tensor, mask_t1: Tensor,
                            alpha: float = ALPHA, automask: bool = False,
                            identity: Tensor | None = None) -> Tensor:
    """Bilateral loss per region item, ``L_ph,r = L_pe(I_t+1, I_t->t+1) + L_pe(I_t, I_t+1->t)``.

    All inputs per item (N): frames ``(N, 3, H, W)`` (the images sampled and compared), depths
    ``(N, 1, H, W)`` of the region in t and t+1, T_fwd / T_bwd ``(N, 4, 4)`` for t -> t+1 and
    t+1 -> t, K ``(N, 3, 3)``, masks ``(N, 1, H, W)``. ``I_t+1->t`` samples frame t+1 at
    ``project(D_t, T_fwd)`` and is compared with frame t inside ``mask_t`` and the warp's validity;
    ``I_t->t+1`` samples frame t at ``project(D_t+1, T_bwd)``, compared inside ``mask_t1``.
    Each direction is a mean over its mask; returns ``(N,)``. ``automask`` (monodepth2's, not the
    paper's): a pixel counts only where the warped frame matches better than the unwarped one, so
    what moves with the camera (a lead car at the ego speed, a static camera) trains nothing.
    ``identity`` ``(N, 1, H, W)``: the unwarped error ``L_pe(I_t, I_t+1)`` if the caller has it
    (it depends on neither depth nor pose, so one per sample serves every scale and region).
    """
    e = bilateral_errors(frames_t, frames_t1, depth_t, depth_t1, T_fwd, T_bwd, K, mask_t, mask_t1, alpha)
    if not automask:
        return bilateral_loss(e)
    identity = (photometric_error(frames_t, frames_t1, alpha) if identity is None else identity).detach()
    return bilateral_loss(e, identity)


def flow_photometric_loss(frames_t: Tensor, frames_t1: Tensor, flow: Tensor, alpha: float = ALPHA) -> Tensor:
    """Self-supervised flow loss: mean L_pe(I_t, I_t+1 warped by flow) over valid pixels.

    frames ``(B, 3, H, W)``, flow ``(B, 2, H, W)`` t -> t+1 at full resolution -> scalar.
    """
    warped, valid = warp_by_flow(frames_t1, flow)
    return masked_mean(photometric_error(frames_t, warped, alpha), valid.to(flow.dtype)).mean()
