"""Read a Parquet file with one clear error: a missing or damaged file is a UserError naming it.

pyarrow raises ``OSError``, ``ArrowInvalid``, ``ArrowNotImplementedError`` and others for damaged
files; readers of user-visible or cached tables go through :func:`read_table` so that the CLI
prints one line instead of a traceback. Parquet has no checksum over the data unless page
checksums were written, so a flipped byte inside a value can read back silently: a reader of a
cache entry's table passes the sha256 its part marker recorded, checked before the table is parsed
(index tables are small; ``jdof-pipe cache verify`` does the same for every file).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa
import pyarrow.parquet as pq

from jdof_pipe.errors import UserError

if TYPE_CHECKING:  # pragma: no cover
    from jdof_pipe.cache.entry import Entry


def read_table(path: str | Path, sha256: str | None = None, **kwargs: Any) -> pa.Table:
    """``pq.read_table(path, **kwargs)``; raises :class:`UserError` naming ``path`` if it cannot be
    read or (given ``sha256``) if its content is not the one recorded."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: Parquet file not found")
    if sha256 is not None and hashlib.sha256(path.read_bytes()).hexdigest() != sha256:
        raise UserError(f"{path}: checksum mismatch with its cache marker (the file changed after it was "
                        "written; `jdof-pipe cache verify --repair` then `run` rebuilds it)")
    try:
        table = pq.read_table(path, **kwargs)
        table.validate(full=True)  # e.g. invalid UTF-8 in a string column would fail later, in to_pylist
        return table
    except Exception as exc:  # pyarrow's error types for a damaged file vary with where the damage is
        raise UserError(f"{path}: corrupt Parquet file ({type(exc).__name__}: {str(exc)[:120]})") from None


def concat_parts(entry: "Entry", folder: str) -> pa.Table:
    """``<folder>/<part>.parquet`` of every part of ``entry``, in part order, as one table: the
    finalize step's concatenation, each file read by :func:`read_table` against its marker's sha256."""
    files = entry.files()
    rels = [f"{folder}/{p}.parquet" for p in entry.parts()]
    return pa.concat_tables([read_table(entry.file(rel), sha256=files.get(rel)) for rel in rels])
