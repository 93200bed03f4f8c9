"""Keep a remote cache's local mirror in step with its store (:mod:`jdof_pipe.cache.remote`) around
a run: an entry's state before it is built, its inputs' files (and whatever lies upstream of them,
which a part's input check reads) before its parts run, its own parts before ``finalize``. Tar
shards are the exception: they are streamed from the store, never downloaded."""

from __future__ import annotations

from typing import Callable, Iterable

from jdof_pipe.cache.entry import Entry
from jdof_pipe.cache.lineage import recorded_input

Echo = Callable[[str], None]
STREAMED = (".tar",)  # read from the store, never copied into the mirror


def pull_state(entry: Entry) -> None:
    """The store's meta.json and part markers of ``entry`` in the mirror (no-op for a local cache)."""
    if entry.remote is not None:
        entry.remote.pull_meta(entry)


def pull_entry(entry: Entry, skip: tuple[str, ...] = ()) -> int:
    """State and every committed file of ``entry`` (but names ending in ``skip``); returns how many
    files came down."""
    remote = entry.remote
    if remote is None:
        return 0
    remote.pull_meta(entry)
    return remote.pull_files(entry, entry.files(), skip) if entry.meta() else 0


def pull_inputs(entries: Iterable[Entry], echo: Echo | None = None) -> None:
    """Pull ``entries`` and, transitively, the inputs their meta.json records, all but their ``.tar``
    shards: the readers stream those from the store (ranged reads, :func:`Entry.location`), so no
    machine keeps a copy of the dataset's shards."""
    seen: set[tuple[str, str]] = set()
    todo = list(entries)
    fetched = 0
    while todo:
        entry = todo.pop()
        if (entry.stage, entry.key) in seen or entry.remote is None:
            continue
        seen.add((entry.stage, entry.key))
        fetched += pull_entry(entry, STREAMED)
        for role in (entry.meta() or {}).get("inputs") or {}:
            up = recorded_input(entry, role)
            if up is not None:
                todo.append(up)
    if fetched and echo is not None:
        echo(f"fetched {fetched} input file(s) from the store into the mirror")


def fetch(entry: Entry, *rels: str) -> None:
    """The committed files ``rels`` of ``entry`` in the mirror (checked against their sha256), for a
    command that reads a few small files of an entry (``results``: its summary.json); no-op locally."""
    remote = entry.remote
    if remote is None:
        return
    remote.pull_meta(entry)
    known = entry.files()
    remote.pull_files(entry, {r: known[r] for r in rels if r in known})
