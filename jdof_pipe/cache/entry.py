"""One cache entry ``<cache>/<stage>/<key>/``: its metadata, part markers and atomic part commits.

Layout::

    meta.json            stage, key, params, inputs, code version, created, host, parts, status
    parts/<part>.json    completion marker: {files: {rel: sha256}, bytes, seconds, cpu_seconds, warm, host,
                         read: {"stage/key": digest of the input files it was built from}}
    parts/_final.json    marker of the files ``finalize`` wrote
    <data files>         at the entry-relative paths the stage asked for
    .staging/, .locks/   private per-attempt folders (removed on commit), flock files (one per part)

A part is complete iff its marker exists. Its files are fsync'ed and renamed into place *before*
the marker is written, so a crash at any point leaves either a complete part or an absent one.
Under a mirror of a remote cache (:mod:`jdof_pipe.cache.remote`) every metadata write and part
commit is also uploaded, the marker last.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import time
import uuid
from pathlib import Path
from typing import Any

from jdof_pipe.atomic import fsync_dir, write_json
from jdof_pipe.cache.keys import sha256_file
from jdof_pipe.cache.lock import PartLock
from jdof_pipe.cache.remote import RemoteCache, remote_of
from jdof_pipe.errors import UserError
from jdof_pipe.stage import PartWriter

FINAL = "_final"
_PART_ID = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")


def now_iso() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


class Entry:
    """Handle on ``<root>/<stage>/<key>``. Cheap to construct; touches the disk only when asked."""

    def __init__(self, root: Path, stage: str, key: str) -> None:
        self.root, self.stage, self.key = Path(root), stage, key
        self.path = self.root / stage / key

    def __repr__(self) -> str:
        return f"Entry({self.stage}/{self.key})"

    @property
    def remote(self) -> RemoteCache | None:
        """The object store behind this entry's cache root, when the root is a mirror of one."""
        return remote_of(self.root)

    def _push_meta(self) -> None:
        self.remote.push_meta(self) if self.remote is not None else None

    @property
    def meta_path(self) -> Path:
        return self.path / "meta.json"

    def meta(self) -> dict[str, Any] | None:
        try:
            meta = json.loads(self.meta_path.read_text())
        except FileNotFoundError:
            return None
        except (json.JSONDecodeError, UnicodeDecodeError):
            meta = None
        if not isinstance(meta, dict) or not isinstance(meta.get("parts"), list):
            raise UserError(f"{self.meta_path}: corrupt cache metadata "
                            "(`jdof-pipe cache verify --repair` removes the entry)")
        return meta

    def meta_problem(self) -> str | None:
        """Why ``meta.json`` exists but cannot be read (None when it is fine or absent)."""
        try:
            self.meta()
        except UserError:
            return "meta.json is unreadable"
        return None

    def create(self, meta: dict[str, Any]) -> dict[str, Any]:
        """Write ``meta.json`` (status partial) unless it exists; return the meta on disk."""
        with PartLock(self.path / ".locks" / "_meta.lock", blocking=True):
            existing = self.meta()
            if existing is not None:
                return existing
            meta = dict(meta, stage=self.stage, key=self.key, status="partial", created=now_iso(),
                        host=socket.gethostname())
            write_json(self.meta_path, meta)
            self._push_meta()
            return meta

    def parts(self) -> list[str]:
        meta = self.meta()
        return list(meta["parts"]) if meta else []

    def is_complete(self) -> bool:
        """Complete per its meta.json; an unreadable meta.json counts as not complete (``run``
        rebuilds it, ``cache verify`` names it)."""
        try:
            meta = self.meta()
        except UserError:
            return False
        return bool(meta) and meta.get("status") == "complete"

    def mark_complete(self) -> None:
        """Set status complete; a ``summary.json`` the stage wrote is copied into meta's ``summary``."""
        with PartLock(self.path / ".locks" / "_meta.lock", blocking=True):
            meta = self.meta() or {}
            if meta.get("status") != "complete":
                meta.update(status="complete", completed=now_iso())
                summary = self.path / "summary.json"
                if summary.is_file():
                    meta["summary"] = json.loads(summary.read_text())
                write_json(self.meta_path, meta)
                self._push_meta()
            # A kill between a part's marker and the removal of its staging folder leaves that folder
            # behind, and a complete part is never restaged: every part is done now, so none is live.
            for stale in (self.path / ".staging").glob("*"):
                shutil.rmtree(stale, ignore_errors=True)

    def marker_path(self, part: str) -> Path:
        return self.path / "parts" / f"{part}.json"

    def marker(self, part: str) -> dict[str, Any] | None:
        try:
            return json.loads(self.marker_path(part).read_text())
        except FileNotFoundError:
            return None
        except (json.JSONDecodeError, UnicodeDecodeError):
            return None  # a damaged marker counts as an absent part: it is rebuilt

    def done_parts(self) -> set[str]:
        folder = self.path / "parts"
        if not folder.is_dir():
            return set()
        return {p.stem for p in folder.glob("*.json") if p.stem != FINAL}

    def file(self, rel: str) -> Path:
        return self.path / rel

    def location(self, rel: str) -> str:
        """Where to read ``rel``: its path, or its store URL when this is a remote cache's mirror and
        the mirror does not hold it (a shard a training run streams)."""
        path = self.path / rel
        if self.remote is not None and not path.is_file():
            return self.remote.url_of(self, rel)
        return str(path)

    def files(self) -> dict[str, str]:
        """All committed files ``{rel: sha256}`` over every part marker (final included)."""
        out: dict[str, str] = {}
        for part in sorted(self.done_parts()) + [FINAL]:
            m = self.marker(part)
            if m:
                out.update(m["files"])
        return out

    def part_files(self, part: str) -> list[str]:
        m = self.marker(part)
        return sorted(m["files"]) if m else []

    def lock(self, part: str) -> PartLock:
        return PartLock(self.path / ".locks" / f"{part}.lock")

    def start_part(self, part: str) -> PartWriter:
        """A writer on a fresh staging folder. Call with the part's lock held."""
        if not _PART_ID.match(part):
            raise ValueError(f"bad part id {part!r}")
        staging_root = self.path / ".staging"
        for stale in staging_root.glob(f"{part}.*"):
            shutil.rmtree(stale, ignore_errors=True)  # left by a killed attempt (we hold the lock)
        staging = staging_root / f"{part}.{os.getpid()}.{uuid.uuid4().hex[:8]}"
        staging.mkdir(parents=True)
        return PartWriter(staging, part)

    def sweep_staging(self) -> int:
        """Remove staging folders left by killed attempts of parts that are complete now (a kill can
        land between a part's marker and the removal of its staging folder). Returns how many."""
        root = self.path / ".staging"
        if not root.is_dir():
            return 0
        done = self.done_parts() | ({FINAL} if self.marker(FINAL) else set())
        removed = 0
        for stale in root.iterdir():
            part = stale.name.split(".")[0]
            if part in done:
                with self.lock(part) as lock:
                    if lock.acquired:
                        shutil.rmtree(stale, ignore_errors=True)
                        removed += 1
        return removed

    def commit_part(self, writer: PartWriter, seconds: float, read: dict[str, str] | None = None,
                    cpu_seconds: float | None = None, warm: bool | None = None) -> dict[str, Any]:
        """Move the staged files into place (fsync + rename each), then write the marker (``read``:
        the digests of the input files the part was built from; ``seconds`` / ``cpu_seconds``: the
        part's wall and CPU time, and ``warm``: False for the first part of this stage its process
        built, which also paid the imports and set-up; ``plan --estimate`` projects from them)."""
        files: dict[str, str] = {}
        total = 0
        dirs: set[Path] = set()
        for rel in writer.files:
            src = writer.staging / rel
            if not src.is_file():
                raise RuntimeError(f"stage {self.stage} part {writer.part} asked for {rel} but did not write it")
            fd = os.open(src, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            files[rel] = sha256_file(src)
            total += src.stat().st_size
            dst = self.path / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, dst)
            dirs.add(dst.parent)
        for d in dirs:
            fsync_dir(d)
        marker = {"part": writer.part, "files": files, "bytes": total, "seconds": round(seconds, 3),
                  "host": socket.gethostname(), "created": now_iso()}
        if cpu_seconds is not None:
            marker["cpu_seconds"] = round(cpu_seconds, 3)
        if warm is not None:
            marker["warm"] = warm
        if read:
            marker["read"] = dict(sorted(read.items()))
        write_json(self.marker_path(writer.part), marker)
        shutil.rmtree(writer.staging, ignore_errors=True)
        if self.remote is not None:
            try:
                self.remote.push_part(self, writer.part, list(files))
            except BaseException:
                self.marker_path(writer.part).unlink(missing_ok=True)  # not on the store: not complete
                raise
        return marker

    def drop_part(self, part: str) -> None:
        """Forget a part (its marker); its files are overwritten when it is rebuilt."""
        if self.remote is not None:
            self.remote.drop_part(self, part)
        self.marker_path(part).unlink(missing_ok=True)

    def verify(self) -> list[tuple[str, str]]:
        """Re-hash every committed file: ``[(path, problem)]`` for each missing or changed one (a
        remote cache's file the mirror does not hold is hashed on the store)."""
        bad: list[tuple[str, str]] = []
        for part in sorted(self.done_parts()) + [FINAL]:
            marker_file = self.marker_path(part)
            if marker_file.exists() and self.marker(part) is None:
                bad.append((str(marker_file), "corrupt part marker"))
                continue
            for rel, digest in (self.marker(part) or {}).get("files", {}).items():
                path = self.path / rel
                if not path.is_file() and self.remote is not None:  # not mirrored: hash it on the store
                    found = self.remote.sha256(self, rel)
                    if found != digest:
                        bad.append((str(path), "missing" if found is None else "checksum mismatch"))
                elif not path.is_file():
                    bad.append((str(path), "missing"))
                elif sha256_file(path) != digest:
                    bad.append((str(path), "checksum mismatch"))
        return bad

    def repair(self, stale_parts: set[str] = frozenset()) -> list[str]:  # type: ignore[assignment]
        """Forget every part with a missing or changed file, and the ``stale_parts`` (built from
        input bytes that have changed since), and the finalize step, which read them, so that the
        next ``run`` rebuilds exactly those parts. Returns the parts dropped."""
        bad_files = {path for path, _ in self.verify()}
        dropped = []
        for part in sorted(self.done_parts()) + [FINAL]:
            marker = self.marker(part)
            corrupt_marker = marker is None and self.marker_path(part).exists()
            if corrupt_marker or part in stale_parts or any(
                    str(self.path / rel) in bad_files for rel in (marker or {}).get("files", {})):
                dropped.append(part)
        if dropped:
            with PartLock(self.path / ".locks" / "_meta.lock", blocking=True):
                for part in dropped:
                    self.drop_part(part)
                if FINAL not in dropped:
                    self.drop_part(FINAL)
                meta = self.meta() or {}
                meta.update(status="partial")
                meta.pop("completed", None)
                write_json(self.meta_path, meta)
                self._push_meta()
        return dropped

    def size_bytes(self) -> int:
        if self.remote is not None:  # the committed bytes, wherever they are
            return sum(int((self.marker(p) or {}).get("bytes", 0)) for p in sorted(self.done_parts()) + [FINAL])
        return sum(p.stat().st_size for p in self.path.rglob("*") if p.is_file())
