"""The streaming triplet reader: exact per-epoch sharding over DDP ranks and DataLoader workers.

Order of one epoch (all pure functions of ``(seed, epoch)``, no global state):

1. the N samples of all shards, numbered in shard order, are permuted by
   ``np.random.default_rng([seed, epoch])`` (:func:`epoch_order`; identity when ``shuffle=False``);
2. the permutation is dealt round-robin to the ``world_size`` ranks (:func:`rank_samples`) under a
   policy for ``N % world_size != 0``:

   * ``"pad"`` (default): every rank gets ``ceil(N / world_size)``; the permutation is extended by
     repeating its first ``(-N) % world_size`` entries (cyclically if N < world_size), and those
     repeats carry ``padded=True``.
     Every sample is yielded at least once, the padded few twice; DDP gets equal step counts.
   * ``"drop_last"``: every rank gets ``N // world_size``; the last ``N % world_size`` entries of
     the permutation (different samples each epoch) are skipped; :func:`dropped_samples` names them.
   * ``"uneven"``: exactly once each; ranks differ by one sample (for evaluation, not DDP training).

3. a rank's list, from position ``start`` (resume), is cut into chunks of ``batch_size`` dealt
   round-robin to the DataLoader workers (:func:`worker_positions`). A ``DataLoader`` with the same
   ``batch_size`` (and its default ``in_order=True``) collects batches from its workers in exactly
   that round-robin order, so the batches it returns follow the rank's list and a resumed run
   continues the same order.

The shuffle is global (any sample may follow any other), so every worker reads every shard by
byte offset (one ``pread`` per sample, see :mod:`jdof_pipe.data.decode`); shards are not split
between ranks or workers.

Samples are dicts: ``key``, ``prev``/``cur``/``next`` uint8 (3, H, W) RGB tensors, ``K`` float32
(3, 3), ``meta``, plus ``index`` (global sample number), ``pos`` (position in the rank's epoch list)
and ``padded``. Extra steps (``iterator -> iterator``, e.g. ``partial(join_npz, lookup=...)``) are
applied in order after decoding.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np
import torch
from torch.utils.data import IterableDataset, get_worker_info

from jdof_pipe.data.decode import ShardFiles, ShardIndex, decode_sample, index_shard, read_raw
from jdof_pipe.errors import UserError

POLICIES = ("pad", "drop_last", "uneven")
Sample = dict[str, Any]
Step = Callable[[Iterator[Sample]], Iterator[Sample]]


def epoch_order(num_samples: int, seed: int, epoch: int, shuffle: bool = True) -> np.ndarray:
    """The epoch's global order: (N,) int64 sample numbers."""
    if int(seed) < 0 or int(epoch) < 0:
        raise UserError(f"seed and epoch must be >= 0, got seed={seed}, epoch={epoch}")
    if not shuffle:
        return np.arange(num_samples, dtype=np.int64)
    return np.random.default_rng([int(seed), int(epoch)]).permutation(num_samples).astype(np.int64)


def rank_samples(
    order: np.ndarray, rank: int, world_size: int, policy: str = "pad"
) -> tuple[np.ndarray, np.ndarray]:
    """Rank ``rank``'s samples (M,) int64 and their ``padded`` flags (M,) bool, per the policy."""
    n = len(order)
    if policy not in POLICIES:
        raise UserError(f"bad sharding policy {policy!r}: expected one of {POLICIES}")
    if not 0 <= rank < world_size:
        raise ValueError(f"rank {rank} outside world_size {world_size}")
    if n == 0 or (policy == "drop_last" and n < world_size):
        raise UserError(f"{n} samples cannot be split over {world_size} ranks with policy {policy!r}")
    if policy == "pad":
        total = -(-n // world_size) * world_size
        ext = np.resize(order, total)
        padded = np.arange(total) >= n
        return ext[rank::world_size], padded[rank::world_size]
    if policy == "drop_last":
        order = order[: n - n % world_size]
    mine = order[rank::world_size]
    return mine, np.zeros(len(mine), dtype=bool)


def dropped_samples(order: np.ndarray, world_size: int, policy: str) -> np.ndarray:
    """The sample numbers no rank yields this epoch (only ``drop_last`` drops any)."""
    if policy != "drop_last":
        return np.zeros(0, dtype=np.int64)
    return order[len(order) - len(order) % world_size:]


def worker_positions(
    num: int, start: int, worker: int, num_workers: int, chunk: int = 1
) -> np.ndarray:
    """Positions in a rank's list (length ``num``) that ``worker`` yields, resuming at ``start``."""
    if not 0 <= start <= num:
        raise UserError(f"cannot resume at sample {start}: the rank's epoch has {num}")
    pos = np.arange(start, num, dtype=np.int64)
    return pos[((pos - start) // max(1, chunk)) % num_workers == worker]


class SampleTable:
    """All samples of a list of shards, numbered in shard order; opens files lazily per process."""

    def __init__(self, indexes: Sequence[ShardIndex]) -> None:
        self.indexes = list(indexes)
        self.offsets = np.cumsum([0] + [len(ix) for ix in self.indexes]).astype(np.int64)

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def locate(self, i: int) -> tuple[int, int]:
        """Global sample number -> (shard number, sample number within the shard)."""
        s = int(np.searchsorted(self.offsets, i, side="right")) - 1
        return s, int(i - self.offsets[s])

    def key(self, i: int) -> str:
        s, j = self.locate(i)
        return self.indexes[s].keys[j]


def read_samples(
    table: SampleTable, samples: np.ndarray, padded: np.ndarray, positions: np.ndarray
) -> Iterator[Sample]:
    """Yield decoded samples ``samples[p]`` for p in ``positions``, with ``index``/``pos``/``padded``."""
    with ShardFiles([ix.path for ix in table.indexes]) as files:
        for p in positions:
            i = int(samples[p])
            s, j = table.locate(i)
            ix = table.indexes[s]
            out = decode_sample(read_raw(files.fd(s), ix, j), ix, j)
            out.update(index=i, pos=int(p), padded=bool(padded[p]))
            yield out


def _default_rank() -> tuple[int, int]:
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return 0, 1


class TripletStream(IterableDataset):
    """Triplets from shards for one rank, usable with ``DataLoader(num_workers >= 0)``.

    ``counts`` (the per-shard sample counts the shard stage records) are checked against the tars.
    ``rank``/``world_size`` default to ``torch.distributed``'s when initialised. Give the DataLoader
    the same ``batch_size`` and ``persistent_workers=False`` (workers must see ``set_epoch``).
    Resume: save ``state_dict(consumed=n)`` (n = samples of this epoch the trainer has consumed on
    this rank, e.g. ``batch["pos"][-1] + 1``; in-process iteration counts by itself) and restore
    it with ``load_state_dict``: the next iteration yields exactly the rest of that epoch. Under
    ``pad`` and ``drop_last`` every rank consumes the same count, so rank 0's state fits all ranks,
    and a state saved on one world size resumes on another (``load_state_dict``).
    """

    def __init__(
        self,
        shards: Sequence[str | Path],
        counts: Sequence[int] | None = None,
        *,
        seed: int = 0,
        epoch: int = 0,
        rank: int | None = None,
        world_size: int | None = None,
        policy: str = "pad",
        shuffle: bool = True,
        batch_size: int = 1,
        steps: Iterable[Step] = (),
    ) -> None:
        super().__init__()
        if counts is not None and len(counts) != len(shards):
            raise UserError(f"{len(shards)} shards but {len(counts)} sample counts")
        r, w = _default_rank()
        self.rank, self.world_size = (r if rank is None else rank), (w if world_size is None else world_size)
        self.table = SampleTable([index_shard(p, None if counts is None else counts[k])
                                  for k, p in enumerate(shards)])
        self.seed, self.policy, self.shuffle = int(seed), policy, bool(shuffle)
        self.batch_size, self.steps = int(batch_size), list(steps)
        rank_samples(np.arange(len(self.table)), self.rank, self.world_size, policy)  # validates
        self.set_epoch(epoch)

    def set_epoch(self, epoch: int) -> None:
        """Start epoch ``epoch`` from its beginning."""
        self.epoch, self.start, self.consumed, self.offset = int(epoch), 0, 0, 0

    def rank_list(self) -> tuple[np.ndarray, np.ndarray]:
        """This rank's samples and padded flags for the current epoch: its share of the epoch's
        global order from position ``offset`` on (0 but after a resume on another world size)."""
        order = epoch_order(len(self.table), self.seed, self.epoch, self.shuffle)[self.offset:]
        if len(order) == 0 or (self.policy == "drop_last" and len(order) < self.world_size):
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool)
        return rank_samples(order, self.rank, self.world_size, self.policy)

    def __len__(self) -> int:
        return len(self.rank_list()[0])

    def __iter__(self) -> Iterator[Sample]:
        info = get_worker_info()
        worker, num_workers = (0, 1) if info is None else (info.id, info.num_workers)
        samples, padded = self.rank_list()
        pos = worker_positions(len(samples), self.start, worker, num_workers, self.batch_size)
        pipe: Iterator[Sample] = read_samples(self.table, samples, padded, pos)
        for step in self.steps:
            pipe = step(pipe)
        for s in pipe:
            if info is None:
                self.consumed = s["pos"] + 1
            yield s

    def state_dict(self, consumed: int | None = None) -> dict[str, Any]:
        """Where this rank stands: epoch, samples consumed of its list (default: counted in-process)
        and the global position its list starts at (``offset``)."""
        if consumed is None:
            consumed = max(self.start, self.consumed)
        return {"epoch": self.epoch, "consumed": int(consumed), "offset": self.offset, "seed": self.seed,
                "num_samples": len(self.table), "world_size": self.world_size, "rank": self.rank,
                "policy": self.policy, "shuffle": self.shuffle}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Resume: the next iteration yields the rest of ``state``'s epoch, in the same global order.

        Elastic: saved by ``N`` ranks and loaded on ``M``, the ranks had consumed the first
        ``offset + consumed * N`` positions of the epoch's global order (round-robin dealing, equal
        counts under ``pad`` and ``drop_last``); the remaining positions are dealt afresh to the
        ``M`` ranks, so each remaining sample comes exactly once (``pad`` may repeat a few, flagged
        ``padded``) and one rank reads them in the order an uninterrupted one-rank run would."""
        for k in ("seed", "num_samples", "policy", "shuffle"):
            mine = self.state_dict()[k]
            if state.get(k) != mine:
                raise UserError(f"cannot resume: saved {k}={state.get(k)!r}, this stream has {mine!r}")
        self.epoch, self.consumed = int(state["epoch"]), 0
        saved_world, offset = int(state["world_size"]), int(state.get("offset", 0))
        if saved_world == self.world_size:
            self.offset, self.start = offset, int(state["consumed"])
        elif self.policy == "uneven":
            raise UserError(f"cannot resume an 'uneven' stream saved by {saved_world} ranks on {self.world_size}")
        else:
            self.offset, self.start = min(len(self.table), offset + int(state["consumed"]) * saved_world), 0
        worker_positions(len(self), self.start, 0, 1)  # validates start

    def global_consumed(self, consumed: int) -> int:
        """Positions of the epoch's global order all ranks have consumed, ``consumed`` samples into
        each rank's list (capped at the epoch's sample count)."""
        return min(len(self.table), self.offset + consumed * self.world_size)


def npz_lookup(paths: Iterable[str | Path]) -> dict[str, tuple[str, str]]:
    """``{key: (npz path, array name)}`` for npz parts whose arrays are named by sample key
    (the segment stage's ``labels`` parts). Reads only the zip directories."""
    out: dict[str, tuple[str, str]] = {}
    for p in paths:
        try:
            with np.load(p, allow_pickle=False) as z:
                names = list(z.files)
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
            raise UserError(f"{p}: not a readable npz: {e}") from None
        for name in names:
            if name in out:
                raise UserError(f"{p}: sample {name!r} also in {out[name][0]}")
            out[name] = (str(p), name)
    return out


def join_npz(
    samples: Iterable[Sample], lookup: Mapping[str, tuple[str, str]], field: str = "labels",
    dtype: str = "uint8", trailing: tuple[int, ...] = (),
) -> Iterator[Sample]:
    """Add ``sample[field]`` = the array ``lookup[key]`` names, as a tensor: ``(H, W) + trailing``
    of ``dtype`` (labels: uint8 (H, W); the flow stage's flow: float16 (H, W, 2)).

    A step for ``TripletStream(steps=[partial(join_npz, lookup=...)])``. The array must match the
    frames' (H, W); a missing key, a bad npz or a mismatch is a :class:`UserError` naming both.
    """
    open_files: dict[str, Any] = {}
    try:
        for s in samples:
            key = s["key"]
            if key not in lookup:
                raise UserError(f"sample {key!r}: no {field!r} array to join (not in the lookup)")
            path, name = lookup[key]
            try:
                if path not in open_files:
                    open_files[path] = np.load(path, allow_pickle=False)
                arr = open_files[path][name]
            except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
                raise UserError(f"{path}: cannot read array {name!r} for sample {key!r}: {e}") from None
            shape = tuple(s["cur"].shape[-2:]) + tuple(trailing)
            if arr.dtype != np.dtype(dtype) or arr.shape != shape:
                raise UserError(f"{path}: array {name!r} is {arr.dtype} {arr.shape}, sample {key!r} "
                                f"needs {dtype} {shape}")
            s[field] = torch.from_numpy(arr)
            yield s
    finally:
        for z in open_files.values():
            z.close()
