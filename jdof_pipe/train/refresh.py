"""Mask refresh (DESIGN §1 item 7): new masks from the current FlowNet, as ordinary cache entries.

The trainer never imports a stage: it exports the FlowNet to a file and asks
:func:`jdof_pipe.derive.build_entry` for the ``flow`` stage with ``source: checkpoint`` on the
training shards, then for the ``segment`` stage on that flow entry (with the manifest's segment
params, ``min_area`` included). Under DDP every rank builds its share of the parts
(``shard_index = rank``) and waits for the rest. The flow entry's key is a hash of the exported
file's bytes, so a resumed run that refreshes from the same weights reuses the same entries.
"""

from __future__ import annotations

from pathlib import Path

import torch.nn as nn

from jdof_pipe.cache.entry import Entry
from jdof_pipe.checkpoint import save_flownet
from jdof_pipe.derive import build_entry
from jdof_pipe.errors import UserError
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.models import ModelConfig
from jdof_pipe.registry import Registry
from jdof_pipe.train.ddp import DistEnv, barrier
from jdof_pipe.train.rng import preserved_rng


def export_path(work: Path, epoch: int) -> Path:
    return work / "refresh" / f"flownet-epoch{epoch:04d}.pt"


def refresh_masks(manifest: Manifest, shards: Entry, flownet: nn.Module, config: ModelConfig, epoch: int,
                  work: Path, env: DistEnv, registry: Registry | None = None) -> tuple[Entry, Entry]:
    """Build (or reuse) the flow and segment entries of the current FlowNet; returns both.

    RNG-neutral (the stage code it runs reseeds torch in deterministic mode)."""
    path = export_path(work, epoch)
    if env.is_main:
        save_flownet(path, flownet, config, info={"epoch": epoch, "exported_by": "train mask refresh"})
    barrier(env)
    was_training = flownet.training
    with preserved_rng():
        flow = build_entry(manifest, "flow", {"source": "checkpoint", "checkpoint": str(path)},
                           {"shards": shards}, registry=registry, shard_index=env.rank,
                           num_shards=env.world_size)
        segment = build_entry(manifest, "segment", {}, {"flow": flow}, registry=registry,
                              shard_index=env.rank, num_shards=env.world_size)
    flownet.train(was_training)
    barrier(env)
    return flow, segment


def flow_of(segment: Entry) -> Entry:
    """The complete flow entry ``segment``'s labels were computed from (its meta's ``flow`` input):
    the cached flow behind the current masks, for ``flow_target: cached``."""
    meta = segment.meta() or {}
    key = (meta.get("inputs", {}).get("flow") or {}).get("key")
    if not key:
        raise UserError(f"{segment.meta_path}: the segment entry names no flow input")
    entry = Entry(segment.root, "flow", key)
    if not entry.is_complete():
        raise UserError(f"{entry.path}: the flow entry behind masks {segment.key} is missing or incomplete "
                        "(removed by `cache gc`?); rerun the flow stage or train with --force")
    return entry


def open_segment(manifest: Manifest, key: str) -> Entry:
    """The complete segment entry ``key`` (a resumed run's current masks)."""
    entry = Entry(manifest.cache_root, "segment", key)
    if not entry.is_complete():
        raise UserError(f"{entry.path}: the mask entry this training run used is missing or incomplete "
                        "(removed by `cache gc`?); rerun with --force to start over")
    return entry
