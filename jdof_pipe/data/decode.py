"""Random access into triplet shards: an index of member offsets per tar, and sample reads.

:func:`index_shard` walks a tar's headers once (no data is read) and checks it: every member a
regular file named ``<key>.<field>``, each sample's five members contiguous and complete, the
archive properly terminated (so a truncated file is an error, not a short epoch) and, when given,
the sample count recorded by the shard stage. A sample is then one ``os.pread`` of the byte range
spanning its members, sliced without copies and decoded by :func:`decode_sample`. A shard of a remote
cache that the mirror does not hold is read from the store by URL (fsspec ranged reads), the same way.
"""

from __future__ import annotations

import os
import tarfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from jdof_pipe.data.shardfmt import FRAMES, IMAGE_FORMATS, decode_image, decode_K, decode_meta
from jdof_pipe.errors import UserError
from jdof_pipe.storage import filesystem, is_url, storage_error, store_errors

BLOCK = 512
FIELDS = ("prev", "cur", "next", "K", "meta")


@dataclass(frozen=True)
class ShardIndex:
    """Where each sample of one shard lies.

    ``keys[i]``; ``start[i]``/``length[i]``: byte range of sample i's members (headers included);
    ``members[i, f] = (offset from start, size)`` of field f in :data:`FIELDS` order, (n, 5, 2) int64.
    """

    path: str
    image_format: str
    keys: tuple[str, ...]
    start: np.ndarray
    length: np.ndarray
    members: np.ndarray

    def __len__(self) -> int:
        return len(self.keys)


def _field_of(ext: str, image_format: str) -> int | None:
    if ext in ("K.npy", "meta.json"):
        return 3 if ext == "K.npy" else 4
    name, _, fmt = ext.partition(".")
    if fmt == image_format and name in FRAMES:
        return FRAMES.index(name)
    return None


def open_shard(path: str | Path) -> Any:
    """A binary file object on a shard: a local file, or the object at a store URL."""
    if is_url(str(path)):
        fs, inner = filesystem(str(path))
        try:
            return fs.open(inner, "rb")
        except FileNotFoundError:
            raise UserError(f"{path}: shard not found on the store") from None
        except store_errors() as exc:
            raise storage_error(str(path), exc) from None
    return open(path, "rb")


def _read_members(path: str | Path) -> tuple[list[tarfile.TarInfo], int]:
    with open_shard(path) as f:  # one open (on a store: one connection) for the headers and the tail
        try:
            with tarfile.open(fileobj=f, mode="r:") as tf:
                members = tf.getmembers()
                end = tf.offset
        except (tarfile.TarError, EOFError, OSError) as e:
            raise UserError(f"{path}: not a readable tar shard: {e}") from None
        f.seek(end)
        tail = f.read(BLOCK)
    if len(tail) < BLOCK or any(tail):
        last = members[-1].name if members else "(none)"
        raise UserError(
            f"{path}: truncated or corrupt tar: no end-of-archive marker after member {last!r} "
            f"(byte {end}); the shard was not completely written"
        )
    return members, end


def index_shard(path: str | Path, expected_count: int | None = None) -> ShardIndex:
    """Index one shard; raises :class:`UserError` naming the file (and member) if it is bad."""
    path = str(path) if is_url(str(path)) else Path(path)
    if isinstance(path, Path) and not path.is_file():
        raise UserError(f"{path}: shard not found")
    members, _ = _read_members(path)
    keys: list[str] = []
    seen: set[str] = set()
    spans: list[list[int]] = []
    table: list[np.ndarray] = []
    fmt = next((m.name.split(".")[-1] for m in members if m.name.split(".")[-1] in IMAGE_FORMATS), "jpg")
    for m in members:
        key, _, ext = m.name.partition(".")
        if not m.isreg() or "/" in m.name:
            raise UserError(f"{path}: member {m.name!r} is not a plain file at the archive root")
        fld = _field_of(ext, fmt)
        if fld is None:
            raise UserError(f"{path}: member {m.name!r} is not a field of a {fmt} triplet sample")
        if not keys or keys[-1] != key:
            if key in seen:
                raise UserError(f"{path}: members of sample {key!r} are not contiguous")
            keys.append(key)
            seen.add(key)
            spans.append([m.offset, 0])
            table.append(np.full((5, 2), -1, dtype=np.int64))
        row = table[-1]
        if row[fld, 0] >= 0:
            raise UserError(f"{path}: member {m.name!r} appears twice")
        row[fld] = (m.offset_data - spans[-1][0], m.size)
        spans[-1][1] = m.offset_data + m.size - spans[-1][0]
    for key, row in zip(keys, table):
        missing = [FIELDS[f] for f in range(5) if row[f, 0] < 0]
        if missing:
            raise UserError(f"{path}: sample {key!r} lacks member(s) {missing}")
    if expected_count is not None and expected_count != len(keys):
        raise UserError(f"{path}: holds {len(keys)} samples, but {expected_count} were recorded")
    arr = np.array(spans, dtype=np.int64).reshape(-1, 2)
    return ShardIndex(str(path), fmt, tuple(keys), arr[:, 0].copy(), arr[:, 1].copy(),
                      np.array(table, dtype=np.int64).reshape(-1, 5, 2))


class ShardFiles:
    """Read-only file descriptors for a list of shards (file objects for store URLs), opened on first
    use, closed on exit."""

    def __init__(self, paths: list[str]) -> None:
        self.paths = paths
        self._fds: dict[int, Any] = {}

    def fd(self, s: int) -> Any:
        """An ``int`` descriptor for a local shard, a file object for a store URL (:func:`pread`)."""
        if s not in self._fds:
            try:
                self._fds[s] = open_shard(self.paths[s]) if is_url(self.paths[s]) else os.open(self.paths[s],
                                                                                              os.O_RDONLY)
            except OSError as e:
                raise UserError(f"{self.paths[s]}: cannot open shard: {e}") from None
        return self._fds[s]

    def __enter__(self) -> "ShardFiles":
        return self

    def __exit__(self, *exc: object) -> None:
        for fd in self._fds.values():
            if isinstance(fd, int):
                os.close(fd)
            else:
                fd.close()
        self._fds.clear()


def pread(fd: Any, n: int, offset: int) -> bytes:
    """``n`` bytes at ``offset`` of a :meth:`ShardFiles.fd` (a descriptor or a store file object)."""
    if isinstance(fd, int):
        return os.pread(fd, n, offset)
    fd.seek(offset)
    return fd.read(n)


def read_raw(fd: Any, index: ShardIndex, i: int) -> bytes:
    """The bytes of sample ``i`` (its members' headers and data) from an open :meth:`ShardFiles.fd`."""
    n = int(index.length[i])
    data = pread(fd, n, int(index.start[i]))
    if len(data) != n:
        raise UserError(f"{index.path}: sample {index.keys[i]!r} is cut short (file changed?)")
    return data


def _chw(rgb: np.ndarray) -> torch.Tensor:
    """(H, W, 3) -> contiguous (3, H, W); ``cv2.split`` into a preallocated array is ~4x faster
    than a numpy transpose copy."""
    out = np.empty((3, *rgb.shape[:2]), dtype=np.uint8)
    planes = cv2.split(rgb, [out[0], out[1], out[2]])
    if not np.may_share_memory(planes[0], out):  # the binding reallocated: copy instead
        out = np.stack(planes)
    return torch.from_numpy(out)


def decode_sample_numpy(raw: bytes, index: ShardIndex, i: int) -> dict[str, Any]:
    """Decode sample ``i`` from :func:`read_raw`'s bytes to numpy: ``key``, ``prev``/``cur``/``next``
    (H, W, 3) uint8 RGB, ``K`` float32 (3, 3), ``meta`` dict (for stages that work in HWC)."""
    view = memoryview(raw)
    key = index.keys[i]
    names = (*(f"{fr}.{index.image_format}" for fr in FRAMES), "K.npy", "meta.json")
    where = [f"{index.path}: member {key}.{n}" for n in names]
    parts = [view[o:o + s] for o, s in index.members[i]]
    frames = [decode_image(parts[f], where[f]) for f in range(3)]
    if len({fr.shape for fr in frames}) != 1:
        raise UserError(f"{index.path}: sample {key!r}: frames differ in size")
    out: dict[str, Any] = {"key": key, **dict(zip(FRAMES, frames))}
    out["K"] = decode_K(parts[3], where[3])
    out["meta"] = decode_meta(parts[4], where[4])
    return out


def decode_sample(raw: bytes, index: ShardIndex, i: int) -> dict[str, Any]:
    """Decode sample ``i`` from :func:`read_raw`'s bytes for training.

    Returns ``key`` (str), ``prev``/``cur``/``next`` uint8 torch tensors (3, H, W) RGB (divide by
    255 for [0, 1]; converting on the accelerator is cheaper), ``K`` float32 (3, 3) tensor, ``meta``.
    """
    out = decode_sample_numpy(raw, index, i)
    for name in FRAMES:
        out[name] = _chw(out[name])
    out["K"] = torch.from_numpy(out["K"])
    return out
