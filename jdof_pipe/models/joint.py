"""The three networks together and their batched forward pass over region copies."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
from torch import Tensor

from jdof_pipe.models.config import ModelConfig
from jdof_pipe.models.depth import DepthNet
from jdof_pipe.models.flow import FlowNet
from jdof_pipe.models.pose import PoseNet


class JointNets(nn.Module):
    """DepthNet, FlowNet and PoseNet as attributes ``depth``, ``flow``, ``pose``."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        config.check()
        self.config = config
        self.depth = DepthNet(config.depth.widths, config.num_scales)
        self.flow = FlowNet(config.flow.widths, config.num_scales)
        self.pose = PoseNet(config.pose.widths, config.pose.head_width)


def count_parameters(module: nn.Module) -> int:
    """Number of parameters (works on ``meta``-device modules too)."""
    return sum(p.numel() for p in module.parameters())


@dataclass
class JointOutputs:
    """Raw network outputs for one batch of B samples and N region copies.

    disp_t, disp_t1: per scale, finest first, ``(N, 1, H/2**s, W/2**s)`` for the masked copies of
    frames t and t+1. pose_fwd, pose_bwd: ``(N, 6)`` vectors for t -> t+1 and t+1 -> t.
    flows: per scale ``(B, 2, H/2**s, W/2**s)``, FlowNet(t, t+1), in pixels of each scale.
    """

    disp_t: list[Tensor]
    disp_t1: list[Tensor]
    pose_fwd: Tensor
    pose_bwd: Tensor
    flows: list[Tensor]


def joint_forward(nets: JointNets, frames_t: Tensor, frames_t1: Tensor,
                  regions_t: Tensor, regions_t1: Tensor, sample_index: Tensor | None = None) -> JointOutputs:
    """One call per network: DepthNet on the 2N region copies, PoseNet on the 2N ordered pairs
    (both directions), FlowNet on the B full frame pairs.

    frames_t, frames_t1: ``(B, 3, H, W)``; regions_t, regions_t1: ``(N, 3, H, W)`` masked copies
    (``jdof_pipe.losses.regions.RegionBatch.images_t`` / ``images_t1``). With ``sample_index``
    ``(N,)`` (the region batch's) the DepthNet runs once on the 2B full frames instead and each
    region copy takes its sample's depth (not the paper, which feeds the masked copies: a region
    then sees its context, and the DepthNet at test time sees what it saw in training).
    """
    n = regions_t.shape[0]
    if sample_index is not None:  # full-frame depth: one DepthNet pass per frame, read per region copy
        b = frames_t.shape[0]
        full = nets.depth(torch.cat((frames_t, frames_t1), dim=0))
        disps = [torch.cat((d[:b][sample_index], d[b:][sample_index]), dim=0) for d in full]
    else:
        disps = nets.depth(torch.cat((regions_t, regions_t1), dim=0))
    pairs = torch.cat((torch.cat((regions_t, regions_t1), dim=1),
                       torch.cat((regions_t1, regions_t), dim=1)), dim=0)
    poses = nets.pose(pairs)
    flows = nets.flow(torch.cat((frames_t, frames_t1), dim=1))
    return JointOutputs(disp_t=[d[:n] for d in disps], disp_t1=[d[n:] for d in disps],
                        pose_fwd=poses[:n], pose_bwd=poses[n:], flows=flows)
