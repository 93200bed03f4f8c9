"""A cache whose durable copy is in object storage (an fsspec URL), worked on in a local mirror.

The store holds the same layout as a local cache (``<stage>/<key>/meta.json``, ``parts/*.json``, the
data files). A process works in its mirror (:func:`jdof_pipe.storage.mirror_dir`), which records its
URL in ``.remote.json``, so every :class:`~jdof_pipe.cache.entry.Entry` under the mirror (in pool
workers, in a trainer's refresh) finds its store without being told.

Commit protocol on a store without rename: a part's data files are uploaded first and its
completion marker (with their sha256s) last, so a crash never leaves a part that looks complete on
the store. The store is the truth: :meth:`RemoteCache.pull_meta` drops a mirror marker the store does
not have (a part committed locally whose upload a kill interrupted) and the part is rebuilt.

Locks: flock guards parts between processes that share a mirror (one machine). Between machines
there is no lock on a store; the marker protocol keeps it correct (two builders of a part write the
same bytes and the same marker, and the part is complete once either marker lands).
"""

from __future__ import annotations

import functools
import json
import shutil
from pathlib import Path
from typing import Any

from jdof_pipe.atomic import write_bytes
from jdof_pipe.cache.keys import sha256_file
from jdof_pipe.errors import UserError
from jdof_pipe.storage import REMOTE_FILE, filesystem, normalise_url, storage_error, store_errors


class RemoteCache:
    """The store at ``url`` and its local ``mirror`` folder."""

    def __init__(self, url: str, mirror: Path) -> None:
        self.url, self.mirror = normalise_url(url), Path(mirror)
        self.fs, self.base = filesystem(self.url)

    def _remote(self, *parts: str) -> str:
        return "/".join((self.base, *parts))

    def _call(self, what: str, fn: Any, *args: Any) -> Any:
        try:
            return fn(*args)
        except FileNotFoundError:
            raise
        except store_errors() as exc:
            raise storage_error(f"{self.url} ({what})", exc) from None

    def check_writable(self) -> None:
        """Write and remove a probe object; a UserError naming the URL when that fails."""
        probe = self._remote(".write-probe")
        self._call("write probe", self.fs.pipe_file, probe, b"")
        self._call("write probe", self.fs.rm_file, probe)

    # -- reads ------------------------------------------------------------------------------
    def url_of(self, entry: Any, rel: str) -> str:
        """The store URL of an entry's file."""
        return f"{self.url}/{entry.stage}/{entry.key}/{rel}"

    def sha256(self, entry: Any, rel: str) -> str | None:
        """The sha256 of an entry's file as the store holds it, streamed (None: not there)."""
        import hashlib

        h = hashlib.sha256()
        try:
            with self._call(rel, self.fs.open, self._remote(entry.stage, entry.key, rel), "rb") as f:
                while block := f.read(1 << 22):
                    h.update(block)
        except FileNotFoundError:
            return None
        return h.hexdigest()

    def _cat(self, rel: str) -> bytes | None:
        try:
            return self._call(rel, self.fs.cat_file, self._remote(rel))
        except FileNotFoundError:
            return None

    def remote_markers(self, stage: str, key: str) -> dict[str, bytes]:
        """``{part: marker bytes}`` of the entry on the store."""
        folder = self._remote(stage, key, "parts")
        try:
            names = self._call(f"{stage}/{key}/parts", self.fs.ls, folder, False)
        except FileNotFoundError:
            return {}
        paths = [str(n) for n in names if str(n).endswith(".json")]
        found = self._call(f"{stage}/{key}/parts", functools.partial(self.fs.cat, on_error="omit"), paths) if paths else {}  # one batch
        return {str(p).rsplit("/", 1)[-1][:-5]: data for p, data in found.items()}

    def pull_meta(self, entry: Any) -> None:
        """Make the mirror's ``meta.json`` and part markers of ``entry`` those of the store (an entry
        the store does not hold is removed from the mirror, with its markers)."""
        meta = self._cat(f"{entry.stage}/{entry.key}/meta.json")
        if meta is None:
            if entry.path.exists():
                shutil.rmtree(entry.path, ignore_errors=True)
            return
        if not entry.meta_path.is_file() or entry.meta_path.read_bytes() != meta:
            write_bytes(entry.meta_path, meta)
        remote = self.remote_markers(entry.stage, entry.key)
        folder = entry.path / "parts"
        for local in folder.glob("*.json") if folder.is_dir() else []:
            if local.stem not in remote:
                local.unlink(missing_ok=True)  # committed here, never uploaded: rebuilt
        for part, data in remote.items():
            path = folder / f"{part}.json"
            if not path.is_file() or path.read_bytes() != data:
                write_bytes(path, data)

    def pull_files(self, entry: Any, files: dict[str, str], skip: tuple[str, ...] = ()) -> int:
        """Download the ``{rel: sha256}`` files the mirror lacks or holds other bytes of (except names
        ending in ``skip``); each is checked against its sha256 before it is renamed into place.
        Returns how many came down."""
        fetched = 0
        for rel, digest in sorted(files.items()):
            if skip and rel.endswith(skip):
                continue
            dst = entry.path / rel
            if dst.is_file() and sha256_file(dst) == digest:
                continue
            data = self._cat(f"{entry.stage}/{entry.key}/{rel}")
            if data is None:
                raise UserError(f"{self.url}/{entry.stage}/{entry.key}/{rel}: missing on the store although "
                                "its part marker lists it; run `jdof-pipe cache verify --repair` on a mirror")
            write_bytes(dst, data)
            if sha256_file(dst) != digest:
                dst.unlink(missing_ok=True)
                raise UserError(f"{self.url}/{entry.stage}/{entry.key}/{rel}: its bytes differ from the "
                                "sha256 in its part marker")
            fetched += 1
        return fetched

    # -- writes -----------------------------------------------------------------------------
    def push_meta(self, entry: Any) -> None:
        self._call("meta.json", self.fs.pipe_file, self._remote(entry.stage, entry.key, "meta.json"),
                   entry.meta_path.read_bytes())

    def push_part(self, entry: Any, part: str, files: list[str]) -> None:
        """Upload a committed part: its files, then its marker (the commit)."""
        for rel in files:
            self._call(rel, self.fs.put_file, str(entry.path / rel), self._remote(entry.stage, entry.key, rel))
        marker = entry.marker_path(part)
        self._call(f"parts/{part}.json", self.fs.pipe_file,
                   self._remote(entry.stage, entry.key, "parts", f"{part}.json"), marker.read_bytes())

    def push_file(self, entry: Any, rel: str) -> None:
        """Upload one file of an entry outside the part protocol (a training run's resume checkpoint)."""
        self._call(rel, self.fs.put_file, str(entry.path / rel), self._remote(entry.stage, entry.key, rel))

    def fetch_file(self, entry: Any, rel: str) -> bool:
        """Download one such file into the mirror if the store has it; returns whether it had."""
        data = self._cat(f"{entry.stage}/{entry.key}/{rel}")
        if data is not None:
            write_bytes(entry.path / rel, data)
        return data is not None

    def remove_file(self, entry: Any, rel: str) -> None:
        try:
            self._call(rel, self.fs.rm_file, self._remote(entry.stage, entry.key, rel))
        except FileNotFoundError:
            pass

    def drop_part(self, entry: Any, part: str) -> None:
        try:
            self._call(f"parts/{part}.json", self.fs.rm_file, self._remote(entry.stage, entry.key, "parts",
                                                                           f"{part}.json"))
        except FileNotFoundError:
            pass

    def remove_entry(self, stage: str, key: str) -> None:
        """Remove an entry from the store: its meta.json first (no longer an entry), then the rest."""
        for rel in ("meta.json", ""):
            try:
                if rel:
                    self._call(rel, self.fs.rm_file, self._remote(stage, key, rel))
                else:
                    self._call(f"{stage}/{key}", self.fs.rm, self._remote(stage, key), True)
            except FileNotFoundError:
                pass

    def entries(self) -> list[tuple[str, str]]:
        """``(stage, key)`` of every entry on the store (those with a meta.json)."""
        try:
            found = self._call("list", self.fs.glob, self._remote("*", "*", "meta.json"))
        except FileNotFoundError:
            return []
        out = []
        for path in found:
            stage, key = str(path).rsplit("/", 3)[-3:-1]
            if not stage.startswith("."):
                out.append((stage, key))
        return sorted(out)


@functools.lru_cache(maxsize=16)
def _remote_for(root: str) -> RemoteCache | None:
    record = Path(root) / REMOTE_FILE
    if not record.is_file():
        return None
    return RemoteCache(json.loads(record.read_text())["url"], Path(root))


def remote_of(root: Path) -> RemoteCache | None:
    """The store behind a cache root that is a mirror, else None (a plain local cache)."""
    return _remote_for(str(Path(root)))
