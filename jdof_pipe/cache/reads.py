"""What a part reads from its input entries: checked against their recorded sha256 before the part
runs, and recorded in the part's marker, so that nothing is built on damaged bytes and ``cache
verify`` can tell an entry built from bytes that have since changed.

Which files a part reads, by rule (no stage declares it):

* a part named like one of the input's parts reads that part's files, and the same-named part of
  that entry's own recorded inputs, recursively (flow part ``000003`` reads ``shards/000003.tar``;
  segment part ``000003`` reads flow part ``000003`` and the shard part behind it). The stages whose
  parts follow their input's (flow, segment, evaluate-depth) make their part lists that way;
* any other part reads the whole input (train reads every shard);
* the finalize step (``_final``) reads only its inputs' finalize outputs;
* every input's ``_final`` files (indexes, ``shards.json``) are always read.

Each file is hashed once per process while its size and mtime stay the same (the memo below), so a
stage whose parts all read one input pays for one pass over it. The digest recorded per input is the
sha256 of the sorted ``(path, sha256)`` pairs its check covered.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Mapping

from jdof_pipe.cache.entry import FINAL, Entry
from jdof_pipe.cache.keys import sha256_file
from jdof_pipe.cache.lineage import recorded_input
from jdof_pipe.errors import UserError

_MEMO: dict[tuple[str, int, int], str] = {}


def _sha256(path: Path) -> str:
    st = path.stat()
    memo_key = (str(path), st.st_size, st.st_mtime_ns)
    if memo_key not in _MEMO:
        _MEMO[memo_key] = sha256_file(path)
    return _MEMO[memo_key]


_REMOTE_OK: set[tuple[str, str]] = set()  # (url, sha256) checked on the store by this process


def _remote_sha256(entry: Entry, rel: str, expected: str) -> str | None:
    assert entry.remote is not None
    url = entry.remote.url_of(entry, rel)
    if (url, expected) not in _REMOTE_OK:
        found = entry.remote.sha256(entry, rel)
        if found != expected:
            return found
        _REMOTE_OK.add((url, expected))
    return expected


def _files_of(entry: Entry, part: str) -> dict[str, str]:
    marker = entry.marker(part)
    return dict(marker["files"]) if marker else {}


def _ref(entry: Entry) -> str:
    return f"{entry.stage}/{entry.key}"


def files_read(entry: Entry, part: str, depth: int = 0) -> dict[str, tuple[Entry, dict[str, str]]]:
    """``{"stage/key": (entry, {rel: recorded sha256})}`` that ``part`` of a stage reading ``entry``
    reads (``entry`` and, for a same-named part, the entries behind it)."""
    own = _files_of(entry, FINAL)
    out: dict[str, tuple[Entry, dict[str, str]]] = {}
    if part == FINAL:
        pass
    elif part in entry.parts():
        own.update(_files_of(entry, part))
        for role in (entry.meta() or {}).get("inputs") or {}:
            up = recorded_input(entry, role)
            if up is None or not up.meta_path.exists() or up.meta_problem() or part not in up.parts():
                continue
            for ref, (e, files) in files_read(up, part, depth + 1).items():
                out.setdefault(ref, (e, {}))[1].update(files)
    elif depth == 0:
        for p in entry.parts():
            own.update(_files_of(entry, p))
    out.setdefault(_ref(entry), (entry, {}))[1].update(own)
    return out


def _digest(files: Mapping[str, str]) -> str:
    return hashlib.sha256(json.dumps(sorted(files.items())).encode()).hexdigest()


def check_reads(stage: str, part: str, inputs: Mapping[str, Entry]) -> dict[str, str]:
    """Re-hash what ``part`` reads; a :class:`UserError` naming the first file whose bytes differ
    from its marker. Returns ``{"stage/key": digest}`` for the part's marker."""
    read: dict[str, str] = {}
    for entry in inputs.values():
        for ref, (e, files) in files_read(entry, part).items():
            for rel, digest in sorted(files.items()):
                path = e.file(rel)
                if not path.is_file() and e.remote is not None:  # streamed from the store: hash it there
                    if _remote_sha256(e, rel, digest) != digest:
                        raise UserError(f"stage {stage} part {part}: input {e.remote.url_of(e, rel)} is missing "
                                        "or changed on the store (sha256 mismatch); not building on it")
                    continue
                if not path.is_file():
                    raise UserError(f"stage {stage} part {part}: input {e.stage}/{e.key} lost {rel}; run "
                                    "`jdof-pipe cache verify --repair`, then rerun (it rebuilds that part first)")
                if _sha256(path) != digest:
                    raise UserError(f"stage {stage} part {part}: input {path} changed since it was built "
                                    "(sha256 mismatch); not building on it. Run `jdof-pipe cache verify "
                                    "--repair`, then rerun (it rebuilds that part first)")
            read[ref] = _digest(files)
    return read


def stale_reads(entry: Entry) -> list[tuple[str, str]]:
    """``[(part, "stage/key")]``: parts of ``entry`` whose marker records an input whose files have
    changed since (rebuilt with other bytes). An input that is gone (``cache gc``) is not stale."""
    out = []
    for part in sorted(entry.done_parts()) + [FINAL]:
        marker = entry.marker(part) or {}
        for ref, digest in sorted((marker.get("read") or {}).items()):
            stage, _, key = ref.partition("/")
            up = Entry(entry.root, stage, key)
            if up.meta_problem() or up.meta() is None:
                continue
            now = _current_digest(entry, part, ref)
            if now is not None and now != digest:
                out.append((part, ref))
    return out


def _current_digest(entry: Entry, part: str, ref: str) -> str | None:
    """The digest ``part`` of ``entry`` would record for input ``ref`` now (None: it is not read)."""
    for role in (entry.meta() or {}).get("inputs") or {}:
        direct = recorded_input(entry, role)
        if direct is None or not direct.meta_path.exists() or direct.meta_problem():
            continue
        found = files_read(direct, part).get(ref)
        if found is not None:
            return _digest(found[1])
    return None
