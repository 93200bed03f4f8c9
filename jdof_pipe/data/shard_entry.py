"""Read a complete ``shard`` cache entry: its shard list, counts and per-part samples."""

from __future__ import annotations

import json
from typing import Any, Iterator

from jdof_pipe.cache.entry import Entry


def shard_list(entry: Entry) -> list[dict[str, Any]]:
    """``[{path (absolute), count, keys, part}]`` in part order, from ``shards.json``."""
    rows = json.loads(entry.file("shards.json").read_text())
    return [dict(r, path=str(entry.file(r["path"])), part=r["path"].split("/")[-1].split(".")[0]) for r in rows]


def iter_part_frames(entry: Entry, part: str) -> Iterator[dict[str, Any]]:
    """Samples of one shard part as numpy: ``key``, ``prev``/``cur``/``next`` (H, W, 3) uint8 RGB, ``K`` (3, 3)."""
    from jdof_pipe.data.decode import ShardFiles, decode_sample_numpy, index_shard, read_raw

    row = next(r for r in shard_list(entry) if r["part"] == part)
    index = index_shard(row["path"], row["count"])
    with ShardFiles([row["path"]]) as files:
        for i in range(len(index)):
            yield decode_sample_numpy(read_raw(files.fd(0), index, i), index, i)
