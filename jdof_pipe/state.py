"""A stage's cache state as ``plan`` and ``status`` report it: done / partial k of n / missing / stale."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from jdof_pipe.cache.store import iter_entries
from jdof_pipe.resolve import Node


@dataclass(frozen=True)
class State:
    state: str  # "done" | "partial" | "missing" | "stale" | "unreadable"
    done: int
    total: int | None

    def __str__(self) -> str:
        if self.state == "partial":
            return f"partial {self.done} of {self.total}"
        return self.state


def node_state(node: Node, manifest_path: Path | None = None) -> State:
    """``stale`` = this key has no entry but the stage has one under another key that was built
    from the same manifest file (``manifest_path``; its params or inputs changed since);
    ``missing`` = never built from this manifest (the cache may hold other manifests' entries);
    ``unreadable`` = its meta.json is damaged (``run`` moves it aside and rebuilds it)."""
    if node.entry.meta_problem():
        return State("unreadable", 0, None)
    meta = node.entry.meta()
    if meta is not None:
        total = len(meta["parts"])
        done = len(node.entry.done_parts() & set(meta["parts"]))
        if meta.get("status") == "complete":
            return State("done", total, total)
        return State("partial", done, total)
    stage_dir = node.entry.root / node.name
    if manifest_path is None or not stage_dir.is_dir():
        return State("missing", 0, None)
    mine = str(Path(manifest_path).resolve())
    ours = any(e.stage == node.name and not e.meta_problem() and (e.meta() or {}).get("manifest") == mine
               for e in iter_entries(node.entry.root))
    return State("stale" if ours else "missing", 0, None)
