"""One joint training step (DESIGN §1 items 2-5): region batch, one forward per network,
objectives with the paper's gradient routing, three optimiser steps.

Per batch the k+1 masked copies of frames t and t+1 of every sample form ONE flat batch of N
items (``build_region_batch``), so DepthNet runs once on 2N images and PoseNet once on 2N pairs
(both directions), whatever the k of each sample. ``bilateral: false`` keeps only the forward
term ``L_pe(I_t, I_t+1->t)`` (depth of t, pose t -> t+1): the backward term's masks are zeroed
before the objectives, which removes that term and its gradient exactly (the t+1 copies still
run through DepthNet, so timings of the two variants are comparable).
"""

from __future__ import annotations

import contextlib
import dataclasses
from typing import ContextManager

import torch
from torch import Tensor

from jdof_pipe.errors import UserError
from jdof_pipe.losses import JointLossConfig, Objectives, build_region_batch, joint_objectives, masks_from_labels
from jdof_pipe.models import JointOutputs, joint_forward
from jdof_pipe.segmentation.regions import IGNORE
from jdof_pipe.train.batch import Batch
from jdof_pipe.train.config import TrainConfig
from jdof_pipe.train.nets import TrainNets
from jdof_pipe.train.optim import step_all, zero_grad


def as_float(out: JointOutputs) -> JointOutputs:
    """Network outputs in float32 (losses run in full precision after a bf16 forward)."""
    return JointOutputs(disp_t=[d.float() for d in out.disp_t], disp_t1=[d.float() for d in out.disp_t1],
                        pose_fwd=out.pose_fwd.float(), pose_bwd=out.pose_bwd.float(),
                        flows=[f.float() for f in out.flows])


def cap_regions(labels: Tensor, max_regions: int | None) -> Tensor:
    """Labels ``(B, H, W)`` with dynamic regions beyond the ``max_regions`` largest merged into the
    primary region 0 (the segment stage numbers them 1..k largest first); None keeps all. Pixels
    of no region (:data:`~jdof_pipe.segmentation.regions.IGNORE`) become -1, which no region mask
    holds (:func:`~jdof_pipe.losses.masks_from_labels`): every loss but smoothness leaves them out."""
    labels = labels.masked_fill(labels == IGNORE, -1)
    return labels if max_regions is None else labels.masked_fill(labels > max_regions, 0)


def paper_objectives(nets: TrainNets, batch: Batch, loss_cfg: JointLossConfig, bilateral: bool = True,
                     autocast: ContextManager | None = None, cached_flow: bool = False,
                     max_regions: int | None = None, full_depth: bool = False) -> tuple[Objectives, int]:
    """The paper's objectives for one batch and N, the number of region copies.

    Needs ``batch.labels`` ``(B, H, W)``; the regions in frame t+1 are ``batch.labels_t1`` (the
    segment stage's labels warped to t+1) or, for a mask entry without them, frame t's again.
    ``cached_flow``: L_flow's target for DepthNet/PoseNet is ``batch.flow`` (the cached flow entry)
    instead of the FlowNet's, counted only where ``batch.flow_valid`` when the entry has it.
    ``max_regions``: at most this many dynamic regions per sample (:func:`cap_regions`); ``full_depth``:
    the DepthNet sees the full frames, not the masked copies (train param ``depth_input: full``)."""
    if batch.labels is None:
        raise UserError(f"method paper needs motion labels; batch {batch.keys[:3]} has none")
    if cached_flow and batch.flow is None:
        raise UserError(f"flow_target cached/initial needs the cached flow; batch {batch.keys[:3]} has none")
    masks_t = masks_from_labels(cap_regions(batch.labels, max_regions))
    masks_t1 = (None if batch.labels_t1 is None else
                masks_from_labels(cap_regions(batch.labels_t1, max_regions), num_regions=masks_t.shape[1]))
    regions = build_region_batch(batch.cur, batch.next, masks_t, masks_t1)
    with autocast or contextlib.nullcontext():
        out = joint_forward(nets, batch.cur, batch.next, regions.images_t, regions.images_t1,  # type: ignore[arg-type]
                            regions.sample_index if full_depth else None)
    out = as_float(out)
    if not bilateral:
        regions = dataclasses.replace(regions, masks_t1=torch.zeros_like(regions.masks_t1))
    target = batch.flow if cached_flow else None
    valid = batch.flow_valid if cached_flow else None
    return (joint_objectives(out, batch.cur, batch.next, batch.K, regions, loss_cfg, flow_target=target,
                             flow_valid=valid),
            int(regions.images_t.shape[0]))


def objectives(nets: TrainNets, batch: Batch, cfg: TrainConfig, autocast: ContextManager | None = None,
               epoch: float | None = None) -> tuple[Objectives, int]:
    """The method's objectives (``paper`` or ``monodepth2``) and the number of masked copies;
    ``epoch`` (fractional) sets lambda's warm-up (``TrainConfig.flow_weight_at``)."""
    if cfg.method == "monodepth2":
        from jdof_pipe.train.baseline import md2_objectives

        static = None
        if cfg.mask_dynamic:
            if batch.labels is None:
                raise UserError(f"mask_dynamic needs motion labels; batch {batch.keys[:3]} has none")
            static = (batch.labels == 0).unsqueeze(1).float()
        return md2_objectives(nets, batch, cfg.loss_config(epoch), autocast, cfg.bilateral, static), batch.size
    return paper_objectives(nets, batch, cfg.loss_config(epoch), cfg.bilateral, autocast, cfg.uses_cached_flow,
                            cfg.max_regions, cfg.depth_input == "full")


def train_step(nets: TrainNets, optims: dict[str, torch.optim.Optimizer], batch: Batch, cfg: TrainConfig,
               autocast: ContextManager | None = None, epoch: float | None = None,
               step: int = 0) -> dict[str, float]:
    """Forward, ``(depth_pose + flow).backward()`` (each objective reaches only its own networks),
    then every optimiser steps (not the DepthNet's while ``cfg.holds_depth(step)``; ``step``: the
    run's optimiser steps before this one). Returns the loss terms, ``total`` and
    ``regions_per_sample`` (k + 1 averaged over the batch). ``epoch``: fractional training progress
    for lambda's warm-up."""
    obj, n = objectives(nets, batch, cfg, autocast, epoch)
    zero_grad(optims)
    total = obj.depth_pose + obj.flow
    total.backward()
    held = cfg.holds_depth(step)
    step_all({k: o for k, o in optims.items() if not (held and k == "depth")})
    lam = cfg.flow_weight if epoch is None else cfg.flow_weight_at(epoch)
    return {**obj.terms, "total": float(total.detach()), "regions_per_sample": n / batch.size,
            "flow_weight": lam}
