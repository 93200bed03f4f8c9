"""Read a complete ``export-gt`` cache entry: its frame index, GT depth and dynamic masks per part.

Layout (written by ``stages/export_gt.py``)::

    gt/<part>.npz        {sample key: (H, W) float32 depth, 0 = no GT}
    masks/<part>.npz     {sample key: (H, W) bool dynamic pixels} (only frames that have one)
    index/<part>.parquet, index.parquet   a row per frame (INDEX_SCHEMA); ``image`` and ``source``
                                          relative to the dataset root (jdof_pipe.data.dataset_paths)
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow as pa

from jdof_pipe.cache.entry import Entry
from jdof_pipe.data.dataset_paths import dataset_root, resolve_source
from jdof_pipe.npzio import load_npz
from jdof_pipe.parquetio import read_table

INDEX_SCHEMA = pa.schema([
    ("key", pa.string()), ("part", pa.string()), ("drive", pa.string()), ("frame", pa.int64()),
    ("side", pa.string()), ("image", pa.string()), ("source", pa.string()), ("height", pa.int64()),
    ("width", pa.int64()), ("n_valid", pa.int64()), ("has_mask", pa.bool_()), ("n_dynamic", pa.int64()),
])


def gt_protocol(entry: Entry) -> str:
    """The ``protocol`` param the GT entry was exported with."""
    meta = entry.meta() or {}
    return str(meta.get("params", {}).get("protocol", "eigen"))


def index_rows(entry: Entry, part: str | None = None) -> list[dict[str, Any]]:
    """Index rows of one part (from ``index/<part>.parquet``) or of the whole entry (``index.parquet``);
    the file's sha256 is checked against the entry's marker (a UserError naming it if it changed)."""
    rel = "index.parquet" if part is None else f"index/{part}.parquet"
    return read_table(entry.file(rel), sha256=entry.files().get(rel)).to_pylist()


def load_part(entry: Entry, part: str) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``(depths, masks)`` of one part: ``{key: (H, W) float32}``, ``{key: (H, W) bool}``."""
    depths = load_npz(entry.file(f"gt/{part}.npz"))
    mask_file = entry.file(f"masks/{part}.npz")
    masks = load_npz(mask_file) if mask_file.is_file() else {}
    return depths, {k: v.astype(bool) for k, v in masks.items()}


def with_image_paths(entry: Entry, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``rows`` with ``image`` and ``source`` as paths to open (resolved against the dataset root)."""
    root = dataset_root(entry)
    return [dict(r, image=str(resolve_source(r["image"], root)), source=str(resolve_source(r["source"], root)))
            for r in rows]
