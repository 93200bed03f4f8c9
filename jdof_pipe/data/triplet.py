"""Training triplets (frames t-1, t, t+1 with K) and their enumeration from a KITTI raw split.

A triplet's key names the sample everywhere (shards, caches, ``cache show-sample``); keys are
checked, never rewritten, by :func:`sanitize_key`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jdof_pipe.data.kitti_raw import date_dir, drive_dir, find_image, kitti_intrinsics
from jdof_pipe.data.splits import SplitEntry
from jdof_pipe.errors import UserError

_KEY = re.compile(r"[A-Za-z0-9_-]{1,80}")


def sanitize_key(s: str) -> str:
    """Return ``s`` if it is a safe sample key, else raise UserError (never rewrites).

    Safe: 1-80 characters of ``[A-Za-z0-9_-]``: hence no ``..``, no path separator, no absolute
    path, and no ``.``, which webdataset would read as the start of an extension (the same rule
    as the shard writer's ``jdof_pipe.data.shardfmt.validate_key``).
    """
    if not isinstance(s, str) or not s:
        raise UserError(f"sample key must be a non-empty string, got {s!r}")
    if not _KEY.fullmatch(s) or ".." in s or s.startswith("."):
        raise UserError(
            f"unsafe sample key {s!r}: only 1-80 characters of [A-Za-z0-9_-] (no dots, no path separators)"
        )
    return s


@dataclass(frozen=True)
class Triplet:
    """Frames t-1, t, t+1 of one camera; ``K`` is 3x3 at the working ``size``.

    Sizes are ``(w, h)``. The source image is cropped to ``crop_box = (left, top, right, bottom)``
    (the whole ``orig_size`` for KITTI) and then resized to ``size``; ``K`` already includes both.
    """

    key: str
    dataset: str
    drive: str
    frame: int
    side: str
    prev: str
    cur: str
    next: str
    K: tuple[tuple[float, float, float], ...]
    orig_size: tuple[int, int]
    size: tuple[int, int]
    crop_box: tuple[int, int, int, int]

    def K_array(self) -> np.ndarray:
        """``(3, 3)`` float64."""
        return np.array(self.K, dtype=np.float64)

    def to_row(self) -> dict[str, Any]:
        """A flat dict for a Parquet row (K as 9 floats, row-major; sizes as w/h columns)."""
        return {
            "key": self.key, "dataset": self.dataset, "drive": self.drive, "frame": self.frame,
            "side": self.side, "prev": self.prev, "cur": self.cur, "next": self.next,
            "K": [float(v) for row in self.K for v in row],
            "orig_w": self.orig_size[0], "orig_h": self.orig_size[1],
            "width": self.size[0], "height": self.size[1], "crop_box": list(self.crop_box),
        }

    @classmethod
    def from_row(cls, row: dict[str, Any]) -> Triplet:
        """Inverse of :meth:`to_row`."""
        return cls(
            key=row["key"], dataset=row["dataset"], drive=row["drive"], frame=int(row["frame"]),
            side=row["side"], prev=row["prev"], cur=row["cur"], next=row["next"],
            K=k_tuple(np.asarray(row["K"], dtype=np.float64).reshape(3, 3)),
            orig_size=(int(row["orig_w"]), int(row["orig_h"])),
            size=(int(row["width"]), int(row["height"])),
            crop_box=tuple(int(v) for v in row["crop_box"]),
        )


@dataclass(frozen=True)
class Skipped:
    """A requested sample left out, and why (e.g. a missing neighbour frame)."""

    key: str
    reason: str


def k_tuple(K: np.ndarray) -> tuple[tuple[float, float, float], ...]:
    """A ``(3, 3)`` array as nested float tuples (hashable, JSON-friendly)."""
    return tuple(tuple(float(v) for v in row) for row in np.asarray(K, dtype=np.float64))


def kitti_key(entry: SplitEntry) -> str:
    """``2011_09_26_drive_0013_sync_0000000002_l``."""
    return sanitize_key(f"{entry.drive}_{entry.frame:010d}_{entry.side}")


def enumerate_kitti_triplets(
    root: str | Path, split_entries: list[SplitEntry], width: int, height: int, stride: int = 1,
    dataset: str = "kitti",
) -> tuple[list[Triplet], list[Skipped]]:
    """Triplets ``(t - stride, t, t + stride)`` for each split entry, in split order.

    ``dataset`` only labels the triplets (e.g. ``"synth"`` for the synthetic world's KITTI layout).

    An entry with a missing frame (itself or a neighbour) or repeating an earlier entry is
    skipped and listed; a missing date or drive folder is a UserError naming the path.
    """
    if stride < 1:
        raise UserError(f"triplet stride must be >= 1, got {stride}")
    if width < 1 or height < 1:
        raise UserError(f"working size must be positive, got {width}x{height}")
    root = Path(root)
    size = (int(width), int(height))
    intrinsics: dict[tuple[str, str], tuple[np.ndarray, tuple[int, int]]] = {}
    triplets: list[Triplet] = []
    skipped: list[Skipped] = []
    seen: set[str] = set()
    drives: dict[str, Path] = {}
    offsets = (-stride, 0, stride)
    for e in split_entries:
        key = kitti_key(e)
        drive = drives.get(e.folder) or drives.setdefault(e.folder, drive_dir(root, e.folder))
        if key in seen:
            skipped.append(Skipped(key, "duplicate of an earlier split entry"))
            continue
        seen.add(key)
        paths = [find_image(drive, e.frame + d, e.side) if e.frame + d >= 0 else None for d in offsets]
        missing = [f"t{d:+d}" if d else "t" for d, p in zip(offsets, paths) if p is None]
        if missing:
            skipped.append(Skipped(key, f"missing frame {', '.join(missing)} in {e.folder} (under the dataset root)"))
            continue
        if (e.date, e.side) not in intrinsics:
            intrinsics[(e.date, e.side)] = kitti_intrinsics(date_dir(root, e.date), e.side, size)
        K, orig = intrinsics[(e.date, e.side)]
        prev, cur, nxt = (str(p) for p in paths)
        triplets.append(Triplet(
            key=key, dataset=dataset, drive=e.drive, frame=e.frame, side=e.side,
            prev=prev, cur=cur, next=nxt, K=k_tuple(K), orig_size=orig, size=size,
            crop_box=(0, 0, orig[0], orig[1]),
        ))
    return triplets, skipped
