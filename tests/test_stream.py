"""The streaming reader: exact sharding over ranks x workers, reproducible shuffles, resume,
real DataLoader workers, the npz join, and errors for bad shards."""

from __future__ import annotations

from collections import Counter
from functools import partial
from itertools import islice
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

import jdof_pipe.data.stream as stream
from jdof_pipe.data.shardfmt import TripletSample
from jdof_pipe.data.stream import (TripletStream, dropped_samples, epoch_order, join_npz, npz_lookup,
                                   rank_samples, worker_positions)
from jdof_pipe.data.tarwriter import write_shard
from jdof_pipe.errors import UserError

H, W = 8, 12


def frame(i: int, t: int) -> np.ndarray:
    """A constant frame whose value encodes (sample, time): PNG keeps it exact."""
    return np.full((H, W, 3), (i * 3 + t) % 251, dtype=np.uint8)


def make_shards(tmp: Path, counts: list[int]) -> list[Path]:
    paths, n = [], 0
    for k, c in enumerate(counts):
        items = [TripletSample(f"k{n + i:04d}", frame(n + i, 0), frame(n + i, 1), frame(n + i, 2),
                               np.eye(3) * (n + i + 1), {"n": n + i}) for i in range(c)]
        paths.append(tmp / f"shard-{k:03d}.tar")
        write_shard(paths[-1], items, image_format="png")
        n += c
    return paths


def simulate(n: int, world: int, workers: int, policy: str, seed: int = 3, epoch: int = 0,
             chunk: int = 1) -> dict[tuple[int, int], list[tuple[int, bool]]]:
    """(rank, worker) -> [(sample, padded)] from the pure sharding functions."""
    order = epoch_order(n, seed, epoch)
    out = {}
    for r in range(world):
        mine, padded = rank_samples(order, r, world, policy)
        for w in range(workers):
            pos = worker_positions(len(mine), 0, w, workers, chunk)
            out[r, w] = [(int(mine[p]), bool(padded[p])) for p in pos]
    return out


@pytest.mark.parametrize("n", [2, 5, 6, 7, 13, 29])
@pytest.mark.parametrize("chunk", [1, 4])
def test_two_ranks_three_workers_cover_every_sample_once(n: int, chunk: int) -> None:
    per_rank = lambda got: [sum(len(got[r, w]) for w in range(3)) for r in range(2)]  # noqa: E731
    got = simulate(n, 2, 3, "uneven", chunk=chunk)
    assert Counter(s for v in got.values() for s, _ in v) == Counter(range(n))
    assert sorted(per_rank(got)) == sorted([n // 2, n - n // 2])

    got = simulate(n, 2, 3, "pad", chunk=chunk)
    real = [s for v in got.values() for s, p in v if not p]
    pads = [s for v in got.values() for s, p in v if p]
    assert Counter(real) == Counter(range(n)) and len(pads) == n % 2
    assert per_rank(got) == [-(-n // 2)] * 2

    got = simulate(n, 2, 3, "drop_last", chunk=chunk)
    kept = [s for v in got.values() for s, _ in v]
    dropped = dropped_samples(epoch_order(n, 3, 0), 2, "drop_last").tolist()
    assert len(kept) == len(set(kept)) and len(dropped) == n % 2
    assert sorted(kept + dropped) == list(range(n))
    assert per_rank(got) == [n // 2] * 2


def test_pad_repeats_cyclically_when_samples_are_fewer_than_ranks() -> None:
    order = epoch_order(2, 0, 0)
    lists = [rank_samples(order, r, 5, "pad") for r in range(5)]
    assert [len(s) for s, _ in lists] == [1] * 5
    assert sorted(int(s[0]) for s, p in lists if not p[0]) == [0, 1]
    with pytest.raises(UserError, match="cannot be split"):
        rank_samples(order, 0, 5, "drop_last")


def test_order_depends_only_on_seed_and_epoch() -> None:
    a, b = epoch_order(50, 7, 2), epoch_order(50, 7, 2)
    np.testing.assert_array_equal(a, b)
    assert sorted(a.tolist()) == list(range(50)) and a.tolist() != list(range(50))
    assert a.tolist() != epoch_order(50, 7, 3).tolist()
    assert a.tolist() != epoch_order(50, 8, 2).tolist()
    assert epoch_order(5, 7, 2, shuffle=False).tolist() == [0, 1, 2, 3, 4]


def test_stream_with_simulated_workers_yields_all_keys(tmp_path: Path, monkeypatch) -> None:
    counts = [4, 1, 6]
    paths = make_shards(tmp_path, counts)
    keys: list[str] = []
    for rank in range(2):
        ds = TripletStream(paths, counts, seed=1, rank=rank, world_size=2, policy="uneven", batch_size=2)
        for w in range(3):
            monkeypatch.setattr(stream, "get_worker_info", lambda w=w: SimpleNamespace(id=w, num_workers=3))
            for s in ds:
                i = int(s["key"][1:])
                assert s["index"] == i and int(s["cur"][0, 0, 0]) == (i * 3 + 1) % 251
                assert s["prev"].dtype == torch.uint8 and s["prev"].shape == (3, H, W)
                assert torch.equal(s["K"], torch.eye(3) * (i + 1)) and s["meta"] == {"n": i}
                keys.append(s["key"])
    assert sorted(keys) == [f"k{i:04d}" for i in range(11)]


def test_resume_yields_exactly_the_rest_in_order(tmp_path: Path) -> None:
    counts = [5, 4]
    paths = make_shards(tmp_path, counts)
    samples = list(TripletStream(paths, counts, seed=5, epoch=1, rank=1, world_size=2))
    full = [s["key"] for s in samples]
    assert len(full) == 5 and [s["padded"] for s in samples] == [False] * 4 + [True]
    ds = TripletStream(paths, counts, seed=5, epoch=1, rank=1, world_size=2)
    head = [s["key"] for s in islice(iter(ds), 3)]
    state = ds.state_dict()
    assert state["consumed"] == 3 and state["epoch"] == 1
    again = TripletStream(paths, counts, seed=5, rank=1, world_size=2)
    again.load_state_dict(state)
    rest = [s["key"] for s in again]
    assert head + rest == full
    again.set_epoch(2)
    assert [s["key"] for s in again] != full
    with pytest.raises(UserError, match="cannot resume: saved seed"):
        TripletStream(paths, counts, seed=6, rank=1, world_size=2).load_state_dict(state)


def test_dataloader_with_two_workers_follows_rank_order_and_resumes(tmp_path: Path) -> None:
    counts = [5, 3, 6]
    paths = make_shards(tmp_path, counts)
    ds = TripletStream(paths, counts, seed=2, epoch=4, batch_size=3)
    ref = [s["key"] for s in ds]
    ds.set_epoch(4)
    loader = DataLoader(ds, batch_size=3, num_workers=2)
    batches = list(loader)
    assert [k for b in batches for k in b["key"]] == ref and sorted(ref) == [f"k{i:04d}" for i in range(14)]
    assert batches[0]["prev"].shape == (3, 3, H, W) and batches[0]["K"].shape == (3, 3, 3)
    consumed = int(batches[1]["pos"][-1]) + 1
    ds.load_state_dict(ds.state_dict(consumed=consumed))
    rest = [k for b in DataLoader(ds, batch_size=3, num_workers=2) for k in b["key"]]
    assert rest == ref[consumed:]


def test_join_npz_adds_labels_and_checks_them(tmp_path: Path) -> None:
    counts = [3, 2]
    paths = make_shards(tmp_path, counts)
    parts = []
    for k, c in enumerate(counts):
        arrays = {f"k{3 * k + i:04d}": np.full((H, W), 3 * k + i, np.uint8) for i in range(c)}
        parts.append(tmp_path / f"labels-{k}.npz")
        np.savez(parts[-1], **arrays)
    lookup = npz_lookup(parts)
    ds = TripletStream(paths, counts, steps=[partial(join_npz, lookup=lookup)])
    got = {s["key"]: s["labels"] for s in DataLoader(ds, batch_size=None, num_workers=2)}
    assert len(got) == 5
    for key, lab in got.items():
        assert lab.dtype == torch.uint8 and lab.shape == (H, W) and int(lab[0, 0]) == int(key[1:])
    del lookup["k0004"]
    with pytest.raises(UserError, match="'k0004'.*not in the lookup"):
        list(TripletStream(paths, counts, steps=[partial(join_npz, lookup=lookup)]))
    np.savez(tmp_path / "bad.npz", k0000=np.zeros((H, W + 1), np.uint8))
    bad = {"k0000": (str(tmp_path / "bad.npz"), "k0000")}
    with pytest.raises(UserError, match=r"bad\.npz.*'k0000'"):
        list(join_npz([{"key": "k0000", "cur": torch.zeros(3, H, W)}], bad))


def test_truncated_shard_or_wrong_count_is_a_user_error(tmp_path: Path) -> None:
    paths = make_shards(tmp_path, [3, 3])
    with pytest.raises(UserError, match="shard-001.tar: holds 3 samples, but 4"):
        TripletStream(paths, [3, 4])
    data = paths[1].read_bytes()
    paths[1].write_bytes(data[: len(data) // 2])
    with pytest.raises(UserError, match="shard-001.tar"):
        TripletStream(paths, [3, 3])


def test_join_npz_adds_float16_flow_with_its_own_shape_check(tmp_path: Path) -> None:
    flow = np.random.default_rng(0).normal(size=(H, W, 2)).astype(np.float16)
    np.savez(tmp_path / "flow.npz", k0000=flow, k0001=flow[..., :1], k0002=flow.astype(np.float32))
    lookup = npz_lookup([tmp_path / "flow.npz"])
    sample = {"key": "k0000", "cur": torch.zeros(3, H, W)}
    (got,) = join_npz([sample], lookup, field="flow", dtype="float16", trailing=(2,))
    assert got["flow"].dtype == torch.float16 and np.array_equal(got["flow"].numpy(), flow)
    for key, problem in (("k0001", r"\(8, 12, 1\)"), ("k0002", "float32")):
        with pytest.raises(UserError, match=rf"flow\.npz: array '{key}' is .*{problem}.* needs float16"):
            list(join_npz([{"key": key, "cur": torch.zeros(3, H, W)}], lookup, field="flow", dtype="float16",
                          trailing=(2,)))
