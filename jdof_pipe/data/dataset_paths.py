"""Source paths inside cache entries are relative to their dataset's root, so an entry's bytes do not
depend on where the cache (which holds the synthetic world) or the dataset lives: a cache built
anywhere, copied, or built by SLURM is byte-identical and reusable as it is.

The root is the entry's recorded ``dataset`` input (the synth stage's entry, in the current cache)
or, for a dataset on disk, the ``root`` its key was made from (``meta.json`` ``extra.root``).
Rows written before this rule hold absolute paths; :func:`resolve_source` takes both.
"""

from __future__ import annotations

import os
from pathlib import Path

from jdof_pipe.cache.entry import Entry
from jdof_pipe.cache.lineage import recorded_input
from jdof_pipe.data.remote_dataset import mirror_of
from jdof_pipe.errors import UserError


def relative_source(path: str | Path, root: str | Path) -> str:
    """``path`` relative to ``root`` in POSIX form when it lies under it, else ``path`` unchanged."""
    rel = os.path.relpath(Path(path).resolve(), Path(root).resolve())
    return Path(rel).as_posix() if not rel.startswith("..") else str(path)


def dataset_root(entry: Entry) -> Path:
    """The dataset root ``entry``'s relative source paths are relative to."""
    up = recorded_input(entry, "dataset")
    if up is not None:
        return up.path
    root = ((entry.meta() or {}).get("extra") or {}).get("root")
    if not root:
        raise UserError(f"{entry.meta_path}: the {entry.stage} entry records no dataset root")
    return mirror_of(str(root))  # a dataset in object storage is read from its local mirror


def resolve_source(path: str, root: Path) -> Path:
    """An entry's source path as a file to open (relative ones against ``root``)."""
    p = Path(path)
    return p if p.is_absolute() else root / p
