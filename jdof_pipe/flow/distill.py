"""FlowNet warm-up by distillation: regress a cached flow (e.g. OpenCV DIS), the ``distill`` objective.

The photometric warm-up (:mod:`.pretrain_loss`) has to discover correspondence from pixels alone and
learns next to nothing in a few CPU minutes (issue 6: 80 steps ended at an EPE of 8.2 px against a
DIS flow of mean length 8.4 px). Regressing the cached flow is a direct signal: on the synthetic
demo 300 steps bring the EPE against DIS from 8.2 to 3.7 px. Its use in joint training: the
FlowNet's L_flow target is the synthesised flow, whose size grows as depth and pose learn; a FlowNet
that starts at ~0 px falls behind it (that loss term rose on 3 of 4 seeds), one that starts near the
real flow follows it down.

Loss: :func:`jdof_pipe.losses.flow_loss.multiscale_flow_loss`, the mean end-point error over the
FlowNet's scales against the target at full resolution, in pixels.
"""

from __future__ import annotations

import contextlib

import torch
from torch import Tensor

from jdof_pipe.losses.flow_loss import flow_epe_loss, multiscale_flow_loss
from jdof_pipe.speed import Autocast


def distill_step(net: torch.nn.Module, optimizer: torch.optim.Optimizer, cur: Tensor, nxt: Tensor,
                 target: Tensor, autocast: Autocast = contextlib.nullcontext) -> dict[str, float]:
    """One optimiser step: cur, nxt ``(B, 3, H, W)`` uint8 (or float in [0, 1]); target ``(B, 2, H, W)``
    px, t -> t+1. Returns ``loss`` (multi-scale EPE), ``epe`` (finest scale), ``target_px`` (the
    target's mean length) and the batch's mean predicted flow ``mean_u``/``mean_v`` (px)."""
    if cur.dtype == torch.uint8:
        cur, nxt = cur.float() / 255.0, nxt.float() / 255.0
    target = target.float()
    if target.shape[0] != cur.shape[0] or target.shape[1] != 2 or target.shape[-2:] != cur.shape[-2:]:
        raise ValueError(f"target flow {tuple(target.shape)} does not fit frames {tuple(cur.shape)}")
    with autocast():  # the forward pass; the loss in float32
        flows = net(torch.cat((cur, nxt), dim=1))
    flows = [f.float() for f in flows]
    loss = multiscale_flow_loss(flows, target)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    finest = flows[0].detach()
    mean = finest.mean(dim=(0, 2, 3))
    return {"loss": float(loss.detach()), "epe": float(flow_epe_loss(finest, target)),
            "target_px": float(target.norm(dim=1).mean()), "mean_u": float(mean[0]), "mean_v": float(mean[1])}
