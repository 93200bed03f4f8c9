"""A segment entry's files, the one owner of their paths (written by ``stages/segment.py``; read by
the trainer, ``cache show-sample`` and the report)::

    labels/<part>.npz      {sample key: (H, W) uint8 labels of frame t: 0 = primary, 1..k dynamic}
    labels_t1/<part>.npz   the same regions forward-warped to frame t+1 (segment stage v3 on)
    regions/<part>.parquet one row per region (key, shard, region, area, flow statistics, ...)
    quality/<part>.json    mask recall / precision counts against the synthetic world's GT
    regions.parquet, summary.json   the whole entry (finalize)
"""

from __future__ import annotations

import numpy as np

from jdof_pipe.cache.entry import Entry
from jdof_pipe.npzio import load_npz

LABELS, LABELS_T1 = "labels", "labels_t1"


def labels_file(part: str, t1: bool = False) -> str:
    """The entry-relative path of one part's labels (frame t, or t+1 with ``t1``)."""
    return f"{LABELS_T1 if t1 else LABELS}/{part}.npz"


def regions_file(part: str) -> str:
    return f"regions/{part}.parquet"


def quality_file(part: str) -> str:
    return f"quality/{part}.json"


def load_labels(segment: Entry, part: str, t1: bool = False) -> dict[str, np.ndarray]:
    """``{sample key: (H, W) uint8}`` of one part."""
    return load_npz(segment.file(labels_file(part, t1)))


def label_files(segment: Entry, t1: bool = False) -> list:
    """Every part's labels file, in part order."""
    return [segment.file(labels_file(p, t1)) for p in segment.parts()]


def has_labels_t1(segment: Entry) -> bool:
    """Whether every part of ``segment`` committed its t+1 labels (segment stage v3 on)."""
    return all(labels_file(p, True) in segment.part_files(p) for p in segment.parts())
