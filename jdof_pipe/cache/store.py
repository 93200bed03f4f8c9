"""The cache as a whole: list entries, verify them, collect garbage."""

from __future__ import annotations

import shutil
import uuid
from pathlib import Path
from typing import Iterable, Iterator

from jdof_pipe.cache.entry import Entry


def iter_entries(root: Path) -> Iterator[Entry]:
    """Every ``<root>/<stage>/<key>/meta.json`` entry, sorted by stage then key."""
    root = Path(root)
    if not root.is_dir():
        return
    for stage_dir in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        for key_dir in sorted(p for p in stage_dir.iterdir() if p.is_dir()):
            if (key_dir / "meta.json").is_file():
                yield Entry(root, stage_dir.name, key_dir.name)


def remove_entry(entry: Entry) -> None:
    """Remove an entry: rename it out of sight first, so no reader sees it half-deleted."""
    trash = entry.root / ".trash" / f"{entry.stage}-{entry.key}-{uuid.uuid4().hex[:8]}"
    trash.parent.mkdir(parents=True, exist_ok=True)
    entry.path.rename(trash)
    shutil.rmtree(trash, ignore_errors=True)


def unreferenced(root: Path, keep: Iterable[tuple[str, str]]) -> list[Entry]:
    """Entries whose ``(stage, key)`` is not in ``keep`` nor produced by a kept entry."""
    keep_set = set(keep)
    entries = list(iter_entries(root))
    for e in entries:  # entries a kept entry produced (e.g. the trainer's refreshed masks) are kept
        if (e.stage, e.key) in keep_set:
            for child in (e.meta() or {}).get("produces", []):
                keep_set.add(tuple(child))
    return [e for e in entries if (e.stage, e.key) not in keep_set]
