"""Gradient routing of the joint objective (DESIGN §1 item 5).

DepthNet and PoseNet minimise ``L_ph + lambda L_flow`` with the FlowNet's flow detached (a constant
for them); FlowNet minimises ``L_flow`` alone with the synthesised flow detached. Because each
objective only reaches its own networks, ``(obj.depth_pose + obj.flow).backward()`` in one call
gives every network exactly its paper gradient (and separate optimisers per net then step).

Scales: every disparity scale is upsampled to full resolution (monodepth2) and gives its own L_ph
and L_flow against the finest FlowNet output; every FlowNet scale is brought to full resolution
(:func:`resize_flow`) and compared with the flow synthesised from the finest depth. Each objective
is the mean over its scales. L_flow is averaged over pixels that belong to some region.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import Tensor

from jdof_pipe.geometry.pose import pose_vec_to_mat
from jdof_pipe.losses.flow_loss import flow_epe_loss, multiscale_flow_loss, synthesize_flow
from jdof_pipe.losses.photometric import ALPHA, WarpErrors, bilateral_errors, bilateral_loss, photometric_error
from jdof_pipe.losses.regions import RegionBatch, composite, sum_over_regions
from jdof_pipe.losses.smoothness import disparity_smoothness
from jdof_pipe.models.depth import disp_to_depth
from jdof_pipe.models.joint import JointOutputs


@dataclass(frozen=True)
class JointLossConfig:
    """alpha of L_pe, lambda (flow_weight), optional disparity smoothness (the paper uses none;
    weighted ``w / 2**s`` per scale as monodepth2) and the depth range of ``disp_to_depth``.
    ``automask``: monodepth2's auto-mask inside every region's L_ph (the paper has none).
    ``dynamic_depth``: False = the dynamic regions' (1..k) L_ph and L_flow do not reach the DepthNet:
    a region with its own pose fixes its depth only up to scale, so those terms train the PoseNet
    and leave the depth of moving objects to what the DepthNet learns from static scenes. The
    smoothness term (scale-free) still reaches it on every region.
    ``flow_automask`` (None = off, the paper): the auto-mask for the DepthNet/PoseNet's L_flow, with
    a margin m in L_pe units: a pixel's L_flow counts only where its warped error is at most the
    unwarped one + m. What moves with the camera (a car ahead) is what the warp explains worse than
    no warp; without this L_flow drags it towards infinite depth. The margin keeps textureless
    pixels (road), where the two errors tie and L_flow is the only signal."""

    alpha: float = ALPHA
    flow_weight: float = 0.1
    smoothness_weight: float = 0.0
    min_depth: float = 0.1
    max_depth: float = 100.0
    automask: bool = False
    dynamic_depth: bool = True
    flow_automask: float | None = None


@dataclass
class Objectives:
    """depth_pose, flow: scalar objectives; terms: detached scalars for logging; depth
    ``(B, 1, H, W)`` composite region depth and synth_flow ``(B, 2, H, W)``, both finest, detached."""

    depth_pose: Tensor
    flow: Tensor
    depth: Tensor
    synth_flow: Tensor
    terms: dict[str, float] = field(default_factory=dict)


def _static_only(depth: Tensor, regions: RegionBatch) -> Tensor:
    """``depth (N, 1, H, W)`` with the gradient of the dynamic items (region > 0) cut."""
    dynamic = (regions.region_index > 0).view(-1, 1, 1, 1)
    return torch.where(dynamic, depth.detach(), depth)


def _flow_valid(covered: Tensor, errors: WarpErrors, identity: Tensor | None, regions: RegionBatch,
                config: JointLossConfig) -> Tensor:
    """``(B, 1, H, W)`` bool: where L_flow counts, ``covered`` less what ``flow_automask`` leaves out."""
    if config.flow_automask is None:
        return covered
    assert identity is not None  # joint_objectives computes it whenever flow_automask is set
    keep = (errors.err_t.detach() <= identity + config.flow_automask).to(identity.dtype)
    return covered & (composite(keep, regions.masks_t, regions.sample_index, regions.batch_size) > 0)


def joint_objectives(out: JointOutputs, frames_t: Tensor, frames_t1: Tensor, K: Tensor,
                     regions: RegionBatch, config: JointLossConfig = JointLossConfig(),
                     flow_target: Tensor | None = None, flow_valid: Tensor | None = None) -> Objectives:
    """The two objectives from one forward pass.

    frames ``(B, 3, H, W)``, K ``(B, 3, 3)`` at full resolution, regions over those B samples;
    flow_target ``(B, 2, H, W)``:
    the flow DepthNet/PoseNet's L_flow compares the synthesised flow with (default: the FlowNet's
    finest output, detached, as the paper; e.g. a cached DIS flow to break the cold start);
    flow_valid ``(B, 1, H, W)`` bool or None: L_flow counts only there (the target's own validity,
    :mod:`jdof_pipe.flow.validity`).
    """
    b, _, h, w = frames_t.shape
    idx = regions.sample_index
    Kn, ft, ft1 = K[idx], frames_t[idx], frames_t1[idx]
    T_fwd, T_bwd = pose_vec_to_mat(out.pose_fwd), pose_vec_to_mat(out.pose_bwd)
    covered = composite(torch.ones_like(regions.masks_t), regions.masks_t, idx, b) > 0
    flow_covered = covered if flow_valid is None else covered & flow_valid
    target = out.flows[0].detach() if flow_target is None else flow_target.detach()
    if tuple(target.shape[-2:]) != (h, w):
        raise ValueError(f"finest flow is {tuple(target.shape[-2:])}, frames are {(h, w)}")

    masks = config.automask or config.flow_automask is not None
    identity = (photometric_error(frames_t, frames_t1, config.alpha)[idx].detach() if masks
                else None)  # the auto-masks' unwarped error: one per sample for every scale and region
    ph_terms, fl_terms, sm_terms = [], [], []
    depth0 = synth0 = None
    for s, (d_t, d_t1) in enumerate(zip(out.disp_t, out.disp_t1)):
        up_t = F.interpolate(d_t, size=(h, w), mode="bilinear", align_corners=False)
        up_t1 = F.interpolate(d_t1, size=(h, w), mode="bilinear", align_corners=False)
        _, depth_t = disp_to_depth(up_t, config.min_depth, config.max_depth)
        _, depth_t1 = disp_to_depth(up_t1, config.min_depth, config.max_depth)
        if not config.dynamic_depth:
            depth_t, depth_t1 = _static_only(depth_t, regions), _static_only(depth_t1, regions)
        errors = bilateral_errors(ft, ft1, depth_t, depth_t1, T_fwd, T_bwd, Kn, regions.masks_t,
                                  regions.masks_t1, config.alpha)
        per_item = bilateral_loss(errors, identity if config.automask else None)
        ph_terms.append(sum_over_regions(per_item, idx, b).mean())
        synth = synthesize_flow(depth_t, T_fwd, Kn, regions.masks_t, idx, b)
        fl_terms.append(flow_epe_loss(synth, target, _flow_valid(flow_covered, errors, identity, regions, config)))
        if config.smoothness_weight > 0:
            img = F.interpolate(regions.images_t, size=d_t.shape[-2:], mode="area")
            sm_terms.append(disparity_smoothness(d_t, img) / (2 ** s))
        if s == 0:
            depth0, synth0 = composite(depth_t, regions.masks_t, idx, b), synth

    l_ph = torch.stack(ph_terms).mean()
    l_flow_dp = torch.stack(fl_terms).mean()
    depth_pose = l_ph + config.flow_weight * l_flow_dp
    l_smooth = torch.stack(sm_terms).mean() if sm_terms else torch.zeros((), device=l_ph.device)
    depth_pose = depth_pose + config.smoothness_weight * l_smooth
    assert synth0 is not None and depth0 is not None
    flow_obj = multiscale_flow_loss(out.flows, synth0.detach(), covered)
    terms = {"ph": float(l_ph.detach()), "flow_dp": float(l_flow_dp.detach()),
             "flow_net": float(flow_obj.detach()), "smooth": float(l_smooth.detach())}
    return Objectives(depth_pose=depth_pose, flow=flow_obj, depth=depth0.detach(),
                      synth_flow=synth0.detach(), terms=terms)
