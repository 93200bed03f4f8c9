"""The training reader: the shard entry's triplets, joined with the current mask entry's labels
(frame t's and, when the entry has them, frame t+1's: ``labels_t1``; older entries hold frame t's only).

One :class:`~jdof_pipe.data.stream.TripletStream` per epoch (a refresh changes the label join),
seeded with the run's seed, so the epoch's order is a pure function of (seed, epoch) and a resumed
run continues it from the reader state saved in the checkpoint.
"""

from __future__ import annotations

from functools import partial
from typing import Any, Mapping

from torch.utils.data import DataLoader

from jdof_pipe.cache.entry import Entry
from jdof_pipe.data.shard_entry import shard_list
from jdof_pipe.data.stream import TripletStream, join_npz, npz_lookup
from jdof_pipe.flow.layout import flow_files, has_valid, valid_files
from jdof_pipe.segmentation.layout import has_labels_t1, label_files
from jdof_pipe.train.batch import collate
from jdof_pipe.train.ddp import DistEnv
from jdof_pipe.train.preempt import ignore_in_worker


def label_lookup(segment: Entry, t1: bool = False) -> dict[str, tuple[str, str]]:
    """``{sample key: (labels npz, array name)}`` over every part of a complete segment entry
    (frame t's labels, or frame t+1's with ``t1``)."""
    return npz_lookup(label_files(segment, t1))


def flow_lookup(flow: Entry) -> dict[str, tuple[str, str]]:
    """``{sample key: (flow npz, array name)}`` over every part of a complete flow entry."""
    return npz_lookup(flow_files(flow))


def make_stream(shards: Entry, seed: int, epoch: int, batch_size: int, env: DistEnv,
                segment: Entry | None = None, reader_state: Mapping[str, Any] | None = None,
                flow: Entry | None = None) -> TripletStream:
    """This rank's stream for ``epoch`` (``pad`` policy: every rank takes the same step count),
    joined with ``segment``'s labels (and ``labels_t1`` where the entry has them) and ``flow``'s
    float16 ``(H, W, 2)`` flow when given (and its uint8 ``(H, W)`` ``flow_valid`` where the entry
    has validity masks), resumed at ``reader_state`` when given."""
    rows = shard_list(shards)
    steps = [partial(join_npz, lookup=label_lookup(segment))] if segment is not None else []
    if segment is not None and has_labels_t1(segment):
        steps.append(partial(join_npz, lookup=label_lookup(segment, t1=True), field="labels_t1"))
    if flow is not None:
        steps.append(partial(join_npz, lookup=flow_lookup(flow), field="flow", dtype="float16", trailing=(2,)))
        if has_valid(flow):  # where that flow is valid (flow params fb_check: true)
            steps.append(partial(join_npz, lookup=npz_lookup(valid_files(flow)), field="flow_valid"))
    stream = TripletStream([r["path"] for r in rows], [r["count"] for r in rows], seed=seed, epoch=epoch,
                           rank=env.rank, world_size=env.world_size, policy="pad", shuffle=True,
                           batch_size=batch_size, steps=steps)
    if reader_state is not None:
        stream.load_state_dict(reader_state)
    return stream


def make_loader(stream: TripletStream, batch_size: int, num_workers: int, env: DistEnv) -> DataLoader:
    """A DataLoader that returns the stream's batches in order (workers deal chunks round-robin);
    its workers ignore the preemption signal (SLURM sends it to every process of the step)."""
    return DataLoader(stream, batch_size=batch_size, num_workers=num_workers, collate_fn=collate,
                      pin_memory=env.device.type == "cuda", persistent_workers=False,
                      worker_init_fn=ignore_in_worker if num_workers > 0 else None,
                      prefetch_factor=4 if num_workers > 0 else None)


def steps_in_epoch(stream: TripletStream, batch_size: int, max_steps: int | None) -> int:
    """Optimiser steps of a whole epoch of ``stream`` (capped by ``max_steps``). After an elastic
    resume (the stream's list starts at global position ``offset``) the cap counts the epoch's
    global samples at this world size: ``max_steps * batch_size * world_size`` minus those done."""
    n = -(-len(stream) // batch_size)
    if max_steps is None:
        return n
    per_step = batch_size * stream.world_size
    return min(n, -(-max(0, max_steps * per_step - stream.offset) // per_step))

