"""Follow an entry's recorded inputs upstream: ``meta.json`` names each input role's stage and key.

A stage may read what lies upstream of its declared inputs (the segment stage reads the shard
samples behind its flow entry): those entries are already in its key, through its inputs' keys.
"""

from __future__ import annotations

from jdof_pipe.cache.entry import Entry
from jdof_pipe.errors import UserError


def recorded_input(entry: Entry, role: str) -> Entry | None:
    """The entry ``entry``'s ``meta.json`` records as its input ``role`` (None: no such input)."""
    meta = entry.meta() or {}
    rec = (meta.get("inputs") or {}).get(role) or {}
    if not rec.get("key"):
        return None
    return Entry(entry.root, str(rec.get("stage") or role), str(rec["key"]))


def upstream_entry(entry: Entry, role: str, why: str = "") -> Entry:
    """The complete entry recorded as ``entry``'s input ``role``; a :class:`UserError` naming both
    when none is recorded or it is missing or incomplete (``why``: what needs it, for the message)."""
    up = recorded_input(entry, role)
    need = f" ({why})" if why else ""
    if up is None:
        raise UserError(f"{entry.meta_path}: the {entry.stage} entry names no {role!r} input{need}")
    if not up.is_complete():
        raise UserError(f"{up.path}: the {up.stage} entry behind {entry.stage} {entry.key} is missing or "
                        f"incomplete (removed by `cache gc`?){need}; rerun the {up.stage} stage")
    return up
