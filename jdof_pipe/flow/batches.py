"""Streamed samples into network batches (consecutive samples of one frame size, a few at a time), and
the frame checks every network source applies to a sample first."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping

import numpy as np

from jdof_pipe.errors import UserError

Sample = Mapping[str, Any]


def frame_batches(samples: Iterable[Sample], batch_size: int,
                  check: Callable[[Sample], None] | None = None) -> Iterator[list[Sample]]:
    """Lists of at most ``batch_size`` consecutive samples whose ``cur`` frames share one shape.

    Samples carry ``key`` and ``cur`` (an ``(H, W, 3)`` array) at least; ``check(sample)`` runs on
    each before it joins a batch (and raises for a bad one). A repeated key is a UserError.
    """
    if batch_size < 1:
        raise UserError(f"batch_size must be >= 1, got {batch_size}")
    seen: set[str] = set()
    batch: list[Sample] = []
    for s in samples:
        key = str(s["key"])
        if check is not None:
            check(s)
        if key in seen:
            raise UserError(f"sample {key!r}: duplicate key")
        seen.add(key)
        if batch and (len(batch) == batch_size or batch[0]["cur"].shape != s["cur"].shape):
            yield batch
            batch = []
        batch.append(s)
    if batch:
        yield batch


def check_frames(cur: Any, nxt: Any, key: str, min_size: int, path: Path) -> None:
    """UserError unless ``cur`` and ``nxt`` are (H, W, 3) uint8 RGB frames of one size with at least
    ``min_size`` px per side (what the nets of checkpoint ``path`` need)."""
    for name, a in (("cur", cur), ("next", nxt)):
        if not isinstance(a, np.ndarray) or a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
            desc = f"{a.dtype} {a.shape}" if isinstance(a, np.ndarray) else type(a).__name__
            raise UserError(f"sample {key!r}: frame {name} must be (H, W, 3) uint8 RGB, got {desc}")
    if cur.shape != nxt.shape:
        raise UserError(f"sample {key!r}: frames differ in size ({cur.shape} vs {nxt.shape})")
    if min(cur.shape[:2]) < min_size:
        raise UserError(f"sample {key!r}: frames of {cur.shape[1]}x{cur.shape[0]} are too small for "
                        f"{path} (at least {min_size} px per side)")
