"""Read a complete ``shard`` cache entry: its shard list, counts, per-part samples and their K."""

from __future__ import annotations

import json
from typing import Any, Iterator

import numpy as np

from jdof_pipe.cache.entry import Entry


def shard_list(entry: Entry) -> list[dict[str, Any]]:
    """``[{path (absolute, or the store URL of a shard a remote cache's mirror does not hold), count,
    keys, part}]`` in part order, from ``shards.json``."""
    rows = json.loads(entry.file("shards.json").read_text())
    return [dict(r, path=entry.location(r["path"]), part=r["path"].split("/")[-1].split(".")[0]) for r in rows]


def iter_part_frames(entry: Entry, part: str) -> Iterator[dict[str, Any]]:
    """Samples of one shard part as numpy: ``key``, ``prev``/``cur``/``next`` (H, W, 3) uint8 RGB, ``K`` (3, 3)."""
    from jdof_pipe.data.decode import ShardFiles, decode_sample_numpy, index_shard, read_raw

    row = next(r for r in shard_list(entry) if r["part"] == part)
    index = index_shard(row["path"], row["count"])
    with ShardFiles([row["path"]]) as files:
        for i in range(len(index)):
            yield decode_sample_numpy(read_raw(files.fd(0), index, i), index, i)


def stored_size(entry: Entry) -> tuple[int, int]:
    """``(w, h)``: the working size the shard entry stored its frames at (its ``width``/``height``)."""
    params = (entry.meta() or {}).get("params", {})
    return int(params["width"]), int(params["height"])


def part_intrinsics(entry: Entry, part: str) -> dict[str, tuple[np.ndarray, dict[str, Any]]]:
    """``{key: (K, meta)}`` of one shard part: each sample's own ``K`` (3, 3) float32 at the stored
    size and its ``meta`` dict, read from its ``K.npy`` and ``meta.json`` members (no image is decoded)."""
    from jdof_pipe.data.decode import FIELDS, ShardFiles, index_shard, pread
    from jdof_pipe.data.shardfmt import decode_K, decode_meta

    row = next(r for r in shard_list(entry) if r["part"] == part)
    index = index_shard(row["path"], row["count"])
    out: dict[str, tuple[np.ndarray, dict[str, Any]]] = {}
    with ShardFiles([row["path"]]) as files:
        for i, key in enumerate(index.keys):
            fields = []
            for name in ("K", "meta"):
                offset, size = (int(v) for v in index.members[i, FIELDS.index(name)])
                fields.append(pread(files.fd(0), size, int(index.start[i]) + offset))
            where = f"{row['path']}: member {key}."
            out[key] = (decode_K(fields[0], where + "K.npy"), decode_meta(fields[1], where + "meta.json"))
    return out


def intrinsics_at(K: np.ndarray, size: tuple[int, int], shape: tuple[int, ...]) -> np.ndarray:
    """``K`` (3, 3) of a ``size = (w, h)`` frame, for an array of that frame at ``shape = (H, W, ...)``
    (e.g. a flow at another resolution): float64, scaled with the pixel-centre convention."""
    import torch

    from jdof_pipe.geometry.camera import scale_intrinsics

    K64 = torch.as_tensor(np.asarray(K, np.float64))
    if (shape[1], shape[0]) == tuple(size):
        return K64.numpy()
    return scale_intrinsics(K64, shape[1] / size[0], shape[0] / size[1]).numpy()
