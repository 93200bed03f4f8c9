"""The monodepth2 baseline from the same code (the ablation's first row): no segmentation.

DepthNet runs on the full frame t; PoseNet once on the 2B temporally ordered pairs (t-1, t) and
(t, t+1) (monodepth2 feeds pairs in time order and inverts the first pose to get t -> t-1). The
depth/pose objective is monodepth2's: per scale (disparity upsampled to full size) the per-pixel
minimum reprojection error over the warped t-1 and t+1 with auto-masking, plus
``SMOOTHNESS / 2**s`` edge-aware smoothness, averaged over scales (``md2_scale_loss``). No flow term
reaches DepthNet/PoseNet. The FlowNet still learns ``L_flow`` against the (detached) rigid flow
synthesised from the finest depth and the t -> t+1 pose, so the run exports a usable FlowNet.

``bilateral=False`` is the ablation's "M (w/o BiE)": one source frame only, t+1 (the same
direction the paper method keeps without BiE, ``L_pe(I_t, I_t+1->t)``): PoseNet runs on the B pairs
(t, t+1), the reprojection minimum and the auto-mask are over {warped t+1, unwarped t+1}; frame
t-1 is not read at all.
"""

from __future__ import annotations

import contextlib
from typing import ContextManager

import torch
import torch.nn.functional as F

from jdof_pipe.geometry import flow_from_depth_pose, invert_pose, pose_vec_to_mat, warp_by_depth_pose
from jdof_pipe.losses import JointLossConfig, Objectives, disparity_smoothness, flow_epe_loss, md2_scale_loss
from jdof_pipe.losses import multiscale_flow_loss
from jdof_pipe.models import disp_to_depth
from jdof_pipe.train.batch import Batch
from jdof_pipe.train.nets import TrainNets

SMOOTHNESS = 1e-3  # monodepth2's disparity_smoothness weight


def _pairs(batch: Batch, bilateral: bool) -> torch.Tensor:
    """PoseNet input: ``(2B, 6, H, W)`` pairs (t-1, t) then (t, t+1); ``(B, 6, H, W)`` (t, t+1) alone
    without BiE."""
    fwd = torch.cat((batch.cur, batch.next), 1)
    return torch.cat((torch.cat((batch.prev, batch.cur), 1), fwd), 0) if bilateral else fwd


def md2_objectives(nets: TrainNets, batch: Batch, loss_cfg: JointLossConfig,
                   autocast: ContextManager | None = None, bilateral: bool = True,
                   static: torch.Tensor | None = None) -> Objectives:
    """Objectives of one batch: ``depth_pose`` (min reprojection + smoothness), ``flow`` (L_flow of
    the FlowNet against the synthesised rigid flow); terms ``ph`` (the reprojection part),
    ``smooth``, ``flow_dp`` (EPE synthesised vs FlowNet, logged only) and ``flow_net``.
    ``bilateral``: sources t-1 and t+1 (monodepth2); False: t+1 only (see the module docstring).
    ``static`` ``(B, 1, H, W)`` {0, 1}: the reprojection loss averages over these pixels only (the
    segmentation's region 0: ``mask_dynamic``); None = every pixel."""
    b, _, h, w = batch.cur.shape
    with autocast or contextlib.nullcontext():
        disps = nets.depth(batch.cur)
        poses = nets.pose(_pairs(batch, bilateral))
        flows = nets.flow(torch.cat((batch.cur, batch.next), 1))
    disps, poses, flows = [d.float() for d in disps], poses.float(), [f.float() for f in flows]
    T_cur_next = pose_vec_to_mat(poses[b:] if bilateral else poses)
    # (source frame, T from t to it): monodepth2 inverts the (t-1, t) pose to get t -> t-1
    sources = [(batch.next, T_cur_next)]
    if bilateral:
        sources.insert(0, (batch.prev, invert_pose(pose_vec_to_mat(poses[:b]))))
    losses, smooth = [], []
    depth0 = None
    for s, disp in enumerate(disps):
        _, depth = disp_to_depth(F.interpolate(disp, size=(h, w), mode="bilinear", align_corners=False),
                                 loss_cfg.min_depth, loss_cfg.max_depth)
        warped = [warp_by_depth_pose(src, depth, T, batch.K)[0] for src, T in sources]
        image = F.interpolate(batch.cur, size=disp.shape[-2:], mode="area")
        losses.append(md2_scale_loss(batch.cur, warped, [src for src, _ in sources], disp, image, s, SMOOTHNESS,
                                     weight=static))
        with torch.no_grad():
            smooth.append(SMOOTHNESS / 2 ** s * disparity_smoothness(disp, image))
        if s == 0:
            depth0 = depth
    assert depth0 is not None
    depth_pose = torch.stack(losses).mean()
    l_smooth = torch.stack(smooth).mean()
    synth = flow_from_depth_pose(depth0, T_cur_next, batch.K)
    flow_obj = multiscale_flow_loss(flows, synth.detach())
    flow_dp = flow_epe_loss(synth.detach(), flows[0].detach())
    terms = {"ph": float(depth_pose.detach() - l_smooth), "flow_dp": float(flow_dp),
             "flow_net": float(flow_obj.detach()), "smooth": float(l_smooth)}
    return Objectives(depth_pose=depth_pose, flow=flow_obj, depth=depth0.detach(), synth_flow=synth.detach(),
                      terms=terms)
