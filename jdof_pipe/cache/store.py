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
    """Remove an entry: rename it out of sight first, so no reader sees it half-deleted (on a
    remote cache's store too: its meta.json goes first)."""
    if entry.remote is not None:
        entry.remote.remove_entry(entry.stage, entry.key)
    trash = entry.root / ".trash" / f"{entry.stage}-{entry.key}-{uuid.uuid4().hex[:8]}"
    trash.parent.mkdir(parents=True, exist_ok=True)
    entry.path.rename(trash)
    shutil.rmtree(trash, ignore_errors=True)


def quarantine_entry(entry: Entry) -> Path:
    """Move an entry whose metadata is unreadable out of the cache, to ``<root>/.quarantine/``, where
    a user can still look at it; the next run rebuilds it under its key. Returns where it went."""
    dest = entry.root / ".quarantine" / f"{entry.stage}-{entry.key}-{uuid.uuid4().hex[:8]}"
    dest.parent.mkdir(parents=True, exist_ok=True)
    entry.path.rename(dest)
    return dest


def produced(entry: Entry) -> list[tuple[str, str]]:
    """``(stage, key)`` of the entries ``entry`` made while it ran (the trainer's mask refreshes): the
    ``produces`` list of its ``summary.json``, which completion copies into meta's ``summary``.
    An unreadable entry produced nothing that can be known."""
    if entry.meta_problem():
        return []
    summary = (entry.meta() or {}).get("summary") or {}
    return [(str(s), str(k)) for s, k in summary.get("produces", [])]


def unreferenced(root: Path, keep: Iterable[tuple[str, str]]) -> list[Entry]:
    """Entries whose ``(stage, key)`` is not in ``keep`` nor produced by a kept entry (transitively)."""
    keep_set = set(keep)
    entries = list(iter_entries(root))
    by_id = {(e.stage, e.key): e for e in entries}
    todo = [by_id[k] for k in keep_set if k in by_id]
    while todo:
        for child in produced(todo.pop()):
            if child not in keep_set:
                keep_set.add(child)
                if child in by_id:
                    todo.append(by_id[child])
    return [e for e in entries if (e.stage, e.key) not in keep_set]
