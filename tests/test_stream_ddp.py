"""A real 2-process gloo run: each rank streams its share and the union is every sample once."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from jdof_pipe.data.shardfmt import TripletSample
from jdof_pipe.data.stream import TripletStream
from jdof_pipe.data.tarwriter import write_shard

COUNTS = [4, 3, 6]  # 13 samples: odd, so "pad" must repeat one


def _rank_main(rank: int, world: int, tmp: str, paths: list[str]) -> None:
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{tmp}/rendezvous", rank=rank, world_size=world)
    try:
        ds = TripletStream(paths, COUNTS, seed=11, epoch=3, batch_size=2)  # rank/world from dist
        keys, padded, steps = [], [], 0
        for batch in torch.utils.data.DataLoader(ds, batch_size=2, num_workers=0):
            flag = torch.ones(1)
            dist.all_reduce(flag)  # a collective per step: both ranks must take equal steps
            keys += batch["key"]
            padded += batch["padded"].tolist()
            steps += 1
        gathered: list = [None] * world
        dist.all_gather_object(gathered, {"rank": ds.rank, "keys": keys, "padded": padded, "steps": steps})
        if rank == 0:
            Path(tmp, "result.json").write_text(json.dumps(gathered))
    finally:
        dist.destroy_process_group()


def test_two_gloo_ranks_cover_every_sample(tmp_path: Path) -> None:
    paths, n = [], 0
    for k, c in enumerate(COUNTS):
        frames = [np.full((6, 8, 3), n + i, np.uint8) for i in range(c)]
        items = [TripletSample(f"s{n + i:03d}", f, f, f, np.eye(3), {}) for i, f in enumerate(frames)]
        paths.append(str(tmp_path / f"{k}.tar"))
        write_shard(paths[-1], items)
        n += c
    mp.spawn(_rank_main, args=(2, str(tmp_path), paths), nprocs=2, join=True)
    result = json.loads((tmp_path / "result.json").read_text())
    assert [r["rank"] for r in result] == [0, 1]
    assert result[0]["steps"] == result[1]["steps"] == 4  # ceil(ceil(13 / 2) / 2)
    real = [k for r in result for k, p in zip(r["keys"], r["padded"]) if not p]
    assert sorted(real) == [f"s{i:03d}" for i in range(n)]
    assert sum(p for r in result for p in r["padded"]) == 1
