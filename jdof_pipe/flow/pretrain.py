"""The FlowNet warm-up loop (optional cold start of the motion masks and of joint training, DESIGN §1).

Two objectives (:class:`PretrainConfig` ``objective``):

* ``photometric`` (self-supervised): each step runs the FlowNet once on ``2B`` stacked pairs,
  ``[t, t+1]`` then ``[t+1, t]``, so the forward and backward flows of the occlusion test come from
  the same call, and takes an Adam step on :func:`jdof_pipe.flow.pretrain_loss.warmup_loss`;
* ``distill``: regress a cached flow, e.g. DIS (:func:`jdof_pipe.flow.distill.distill_step`); the
  batches then carry the target flow as a third tensor.

The loop knows nothing of shards: it takes a function ``epoch -> batches``; :func:`shard_pairs` is
that function for a ``shard`` entry (the streaming reader: seeded order, exact DDP x worker split),
joined with a ``flow`` entry's arrays for ``distill``. On CPU the same seed gives the same
weights. Under an initialised ``torch.distributed`` pass a DDP-wrapped net; the stream splits
samples by rank and ``pad`` gives every rank the same number of steps.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from functools import partial
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import torch
from torch import Tensor
from torch.utils.data import DataLoader

from jdof_pipe.flow.distill import distill_step
from jdof_pipe.flow.objectives import OBJECTIVES
from jdof_pipe.flow.occlusion import A1, A2
from jdof_pipe.flow.pretrain_loss import MAX_OCCLUDED, warmup_loss
from jdof_pipe.losses.photometric import ALPHA
from jdof_pipe.speed import Autocast, frames_in

# frames t and t+1, (B, 3, H, W) uint8 RGB; for ``distill`` also the target flow (B, 2, H, W) px
Batch = tuple[Tensor, ...]


@dataclass(frozen=True)
class PretrainConfig:
    """Optimisation settings (defaults for a run live in the ``flow-pretrain`` stage's params).

    Adam at a constant ``lr``; ``max_steps`` (None: all epochs) caps the total number of steps;
    ``smoothness`` weights the edge-aware term; the occlusion mask applies from step
    ``occlusion_from`` on (before it, every in-image pixel counts) and only in images where it
    covers at most ``max_occluded`` of the pixels; alpha, a1, a2 as DESIGN / UnFlow. With
    ``objective="distill"`` the smoothness and occlusion settings are unused."""

    epochs: int
    lr: float
    smoothness: float
    max_steps: int | None = None
    occlusion_from: int = 0
    max_occluded: float = MAX_OCCLUDED
    alpha: float = ALPHA
    a1: float = A1
    a2: float = A2
    objective: str = "photometric"

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, got {self.objective!r}")


def warmup_step(net: torch.nn.Module, optimizer: torch.optim.Optimizer, cur: Tensor, nxt: Tensor,
                config: PretrainConfig, mask_occlusions: bool = True,
                autocast: Autocast = contextlib.nullcontext) -> dict[str, float]:
    """One optimiser step on a batch: cur, nxt ``(B, 3, H, W)`` uint8 (or float in [0, 1]) on the
    net's device (forward and loss under ``autocast``). Returns the loss terms and the batch's mean
    forward flow ``mean_u``/``mean_v`` (px)."""
    if cur.dtype == torch.uint8:
        cur, nxt = cur.float() / 255.0, nxt.float() / 255.0
    b = cur.shape[0]
    with autocast():
        flows = net(torch.cat((torch.cat((cur, nxt), dim=1), torch.cat((nxt, cur), dim=1)), dim=0))
    flows = [f.float() for f in flows]
    loss = warmup_loss([f[:b] for f in flows], [f[b:] for f in flows], cur, nxt, config.smoothness,
                       config.alpha, config.a1, config.a2, mask_occlusions, config.max_occluded)
    optimizer.zero_grad(set_to_none=True)
    loss.total.backward()
    optimizer.step()
    mean = flows[0][:b].detach().mean(dim=(0, 2, 3))
    return {"loss": float(loss.total.detach()), "photometric": loss.photometric, "smoothness": loss.smoothness,
            "occluded": loss.occluded, "mean_u": float(mean[0]), "mean_v": float(mean[1])}


def pretrain_flownet(net: torch.nn.Module, batches: Callable[[int], Iterable[Batch]], config: PretrainConfig,
                     device: torch.device, log: Callable[[dict[str, Any]], None] | None = None,
                     autocast: Autocast = contextlib.nullcontext, channels_last: bool = False) -> list[dict[str, Any]]:
    """Train ``net`` (already on ``device``) in place; returns one metrics row per step
    (``jdof_pipe.flow.objectives.metrics`` of the objective). ``distill`` batches are ``(cur, next, target flow)``.
    ``autocast`` wraps each forward pass; ``channels_last`` puts the frames in the net's memory format."""
    optimizer = torch.optim.Adam(net.parameters(), lr=config.lr)
    net.train()
    rows: list[dict[str, Any]] = []
    samples = 0
    for epoch in range(config.epochs):
        for batch in batches(epoch):
            if config.max_steps is not None and len(rows) >= config.max_steps:
                break
            cur, nxt = (frames_in(t.to(device, non_blocking=True), channels_last) for t in batch[:2])
            if config.objective == "distill":
                if len(batch) < 3:
                    raise ValueError("the distill objective needs (cur, next, target flow) batches")
                terms = distill_step(net, optimizer, cur, nxt, batch[2].to(device, non_blocking=True), autocast)
            else:
                terms = warmup_step(net, optimizer, cur, nxt, config,
                                    mask_occlusions=len(rows) >= config.occlusion_from, autocast=autocast)
            samples += int(cur.shape[0])
            rows.append({"epoch": epoch, "step": len(rows), "samples": samples, **terms})
            if log is not None:
                log(rows[-1])
        if config.max_steps is not None and len(rows) >= config.max_steps:
            break
    net.eval()
    return rows


def _pair_collate(samples: Sequence[dict[str, Any]]) -> Batch:
    pair = torch.stack([s["cur"] for s in samples]), torch.stack([s["next"] for s in samples])
    if "flow" not in samples[0]:
        return pair
    return (*pair, torch.stack([s["flow"] for s in samples]).permute(0, 3, 1, 2))  # (B, H, W, 2) -> (B, 2, H, W)


def shard_pairs(shards: Sequence[str], counts: Sequence[int], batch_size: int, seed: int, epoch: int,
                workers: int = 0, flow: Mapping[str, tuple[str, str]] | None = None) -> Iterator[Batch]:
    """Epoch ``epoch`` of the shards as ``(cur, next)`` uint8 ``(B, 3, H, W)`` batches in the
    stream's seeded order (``TripletStream``, this process's rank). flow: a ``{sample key: (npz,
    array)}`` lookup of a ``flow`` entry (``jdof_pipe.data.stream.npz_lookup``); when given, each
    batch also carries that flow, ``(B, 2, H, W)`` float16 px (a missing key is a UserError)."""
    from jdof_pipe.data.stream import TripletStream, join_npz

    steps = [partial(join_npz, lookup=flow, field="flow", dtype="float16", trailing=(2,))] if flow else []
    stream = TripletStream(shards, counts, seed=seed, epoch=epoch, batch_size=batch_size, steps=steps)
    yield from DataLoader(stream, batch_size=batch_size, num_workers=workers, collate_fn=_pair_collate)
