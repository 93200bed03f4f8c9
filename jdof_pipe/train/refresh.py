"""Mask refresh (DESIGN §1 item 7): new masks from the current FlowNet, as ordinary cache entries.

The trainer never imports a stage: it exports the FlowNet to a file and asks
:func:`jdof_pipe.derive.build_entry` for the ``flow`` stage with ``source: checkpoint`` on the
training shards, then for the ``segment`` stage on that flow entry (with the manifest's segment
params, ``min_area`` included; ``mode`` overrides the manifest's segment mode). Mode ``rigid``
exports all three nets as a ``kind: train`` checkpoint instead and builds the flow entry with
``rigid: true``, so the segment stage compares the FlowNet's flow with the rigid flow of the
current depth and pose; with ``flow="dis"`` that flow entry is DIS's (the manifest's flow-stage DIS
settings) instead of the FlowNet's, and the exported nets give only the rigid flow; ``backward=True``
adds the flows t -> t-1 (flow param ``backward``), which the rigid test uses where the rigid flow
or the flow t -> t+1 leaves the image. Under DDP every
rank builds its share of the parts (``shard_index = rank``) and waits for the rest. The flow entry's
key is a hash of the exported file's bytes, so a resumed run that refreshes from the same weights
reuses the same entries. The stages run in the trainer's process, which keeps its torch threads
(:func:`jdof_pipe.build.build_parts`).
"""

from __future__ import annotations

from pathlib import Path

import torch.nn as nn

from jdof_pipe.cache.entry import Entry
from jdof_pipe.cache.lineage import upstream_entry
from jdof_pipe.checkpoint import save_flownet, save_nets
from jdof_pipe.derive import build_entry
from jdof_pipe.errors import UserError
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.models import JointNets, ModelConfig
from jdof_pipe.registry import Registry
from jdof_pipe.segmentation.segment import MODES
from jdof_pipe.train.ddp import DistEnv, barrier
from jdof_pipe.train.refresh_plan import REFRESH_FLOWS, refresh_is_rigid
from jdof_pipe.train.rng import preserved_rng


def export_path(work: Path, epoch: int, kind: str = "flownet") -> Path:
    """Where the refresh before ``epoch`` exports its nets: ``kind`` ``flownet`` (the FlowNet alone)
    or ``train`` (all three nets, for mode ``rigid``)."""
    return work / "refresh" / f"{kind}-epoch{epoch:04d}.pt"


def refresh_masks(manifest: Manifest, shards: Entry, flownet: nn.Module, config: ModelConfig, epoch: int,
                  work: Path, env: DistEnv, registry: Registry | None = None, *, mode: str | None = None,
                  nets: JointNets | None = None, flow: str = "flownet",
                  backward: bool = False) -> tuple[Entry, Entry]:
    """Build (or reuse) the flow and segment entries of the current FlowNet; returns both.

    mode: the segment mode (None = the manifest's segment params as they are); ``"rigid"`` (given,
    or the manifest's) needs ``nets``, whose DepthNet and PoseNet are exported with ``flownet``
    (module docstring). flow: ``"flownet"`` (the current FlowNet's flow) or ``"dis"`` (DIS, rigid mode
    only). backward: the flows t -> t-1 too (rigid mode only). RNG-neutral (the stage code it runs
    reseeds torch in deterministic mode)."""
    if mode is not None and mode not in MODES:
        raise UserError(f"mask refresh: mode must be one of {', '.join(MODES)} (or unset), got {mode!r}")
    rigid = refresh_is_rigid(mode, manifest)
    if flow not in REFRESH_FLOWS or (flow == "dis" and not rigid):
        raise UserError(f"mask refresh: flow must be one of {', '.join(REFRESH_FLOWS)}, and dis needs mode rigid "
                        f"(DIS alone would remake the initial masks); got flow {flow!r} with mode {mode!r}")
    if backward and not rigid:
        raise UserError(f"mask refresh: backward flows need mode rigid, got mode {mode!r}")
    exported: dict[str, nn.Module] = {"flow": flownet}
    if rigid:
        if nets is None:
            raise ValueError("refresh_masks(mode='rigid') needs the nets (their DepthNet and PoseNet)")
        exported = {"depth": nets.depth, "pose": nets.pose, "flow": flownet}
    path = export_path(work, epoch, "train" if rigid else "flownet")
    info = {"epoch": epoch, "exported_by": "train mask refresh"}
    if env.is_main:
        if rigid:
            save_nets(path, exported, config, info=info)
        else:
            save_flownet(path, flownet, config, info=info)
    barrier(env)
    was_training = {name: net.training for name, net in exported.items()}
    flow_params = {"source": "dis" if flow == "dis" else "checkpoint", "checkpoint": str(path), "rigid": rigid,
                   **({"backward": True} if backward else {})}
    with preserved_rng():
        flows = build_entry(manifest, "flow", flow_params, {"shards": shards}, registry=registry,
                            shard_index=env.rank, num_shards=env.world_size)
        segment = build_entry(manifest, "segment", {} if mode is None else {"mode": mode}, {"flow": flows},
                              registry=registry, shard_index=env.rank, num_shards=env.world_size)
    for name, net in exported.items():
        net.train(was_training[name])
    barrier(env)
    return flows, segment


def flow_of(segment: Entry) -> Entry:
    """The complete flow entry ``segment``'s labels were computed from (its meta's ``flow`` input):
    the cached flow behind the current masks, for ``flow_target: cached``."""
    return upstream_entry(segment, "flow", f"the flow behind masks {segment.key}; or train with --force")


def open_segment(manifest: Manifest, key: str) -> Entry:
    """The complete segment entry ``key`` (a resumed run's current masks)."""
    entry = Entry(manifest.cache_root, "segment", key)
    if not entry.is_complete():
        raise UserError(f"{entry.path}: the mask entry this training run used is missing or incomplete "
                        "(removed by `cache gc`?); rerun with --force to start over")
    return entry
