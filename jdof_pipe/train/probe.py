"""Loss probe: every loss term on one fixed set of samples, by the initial and the final networks.

The metrics log's epoch means mix batches and, after a mask refresh, masks: the paper's L_ph is a
sum over regions, so an epoch that reads masks with fewer regions logs a smaller L_ph with no
better depth. The probe holds both still: the first ``probe_samples`` samples of epoch 0's order
on rank 0, joined with the run's first mask entry (and the cached flow the run starts with), are
evaluated without gradients before the first step and after the last. ``summary.json`` reports
``probe = {samples, mask_entry, initial, final}``, each term a sample-weighted mean over the
probe's batches (``batch_size`` samples at a time, so its memory is a training step's).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import torch

from jdof_pipe.cache.entry import Entry
from jdof_pipe.models import JointNets
from jdof_pipe.train.batch import to_device
from jdof_pipe.train.config import TrainConfig
from jdof_pipe.train.ddp import DistEnv, autocast
from jdof_pipe.train.nets import TrainNets
from jdof_pipe.train.reader import make_loader, make_stream
from jdof_pipe.train.rng import preserved_rng
from jdof_pipe.train.step import objectives


def probe_batches(shards: Entry, seed: int, cfg: TrainConfig, env: DistEnv, segment: Entry | None,
                  flow: Entry | None) -> list[dict[str, Any]]:
    """The probe's collated CPU batches: the first ``cfg.probe_samples`` samples of epoch 0 as
    one process would read them (the same on every rank count), ``[]`` when the probe is off.
    The training's random streams are left as they were (a DataLoader draws its base seed)."""
    if cfg.probe_samples <= 0:
        return []
    with preserved_rng():
        return _read(shards, seed, cfg, env, segment, flow)


def _read(shards: Entry, seed: int, cfg: TrainConfig, env: DistEnv, segment: Entry | None,
          flow: Entry | None) -> list[dict[str, Any]]:
    solo = dataclasses.replace(env, rank=0, world_size=1)
    stream = make_stream(shards, seed, 0, cfg.batch_size, solo, segment, None, flow)
    out: list[dict[str, Any]] = []
    left = min(cfg.probe_samples, len(stream))
    for raw in make_loader(stream, cfg.batch_size, 0, solo):
        if left <= 0:
            break
        out.append({k: v[:left] for k, v in raw.items()})
        left -= len(raw["key"])
    return out


@torch.no_grad()
def probe_terms(nets: JointNets, batches: list[dict[str, Any]], cfg: TrainConfig, env: DistEnv) -> dict[str, float]:
    """Sample-weighted means of the loss terms (and ``total``, at the full lambda) over ``batches``."""
    plain = TrainNets(depth=nets.depth, pose=nets.pose, flow=nets.flow, raw=nets)
    sums: dict[str, float] = {}
    count = 0
    for raw in batches:
        batch = to_device(raw, env.device, env.channels_last)
        obj, _ = objectives(plain, batch, cfg, autocast(env))
        terms = {**obj.terms, "total": float(obj.depth_pose + obj.flow)}
        for k, v in terms.items():
            sums[k] = sums.get(k, 0.0) + v * batch.size
        count += batch.size
    return {k: v / count for k, v in sums.items()} if count else {}
