"""A dataset whose ``root:`` is an fsspec URL: the stages read a local mirror of it, brought up to date
from the store before they read (:func:`local_root`).

The mirror (:func:`jdof_pipe.storage.mirror_dir`) downloads only what it lacks: an object is fetched
when its size or ETag differs from the ones recorded at its last download (``.sync.json``). For a
KITTI raw dataset with a split file only the drives the split names are fetched (plus the files
directly under the root and the date folders: the calibration). A flock serialises processes of one
machine; each file lands atomically. Cache keys record the URL, not the mirror path.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterable

from jdof_pipe.atomic import write_bytes, write_json
from jdof_pipe.cache.lock import PartLock
from jdof_pipe.errors import UserError
from jdof_pipe.manifest.model import DatasetSpec
from jdof_pipe.progress import progress
from jdof_pipe.storage import filesystem, mirror_dir, storage_error, store_errors

SYNC_FILE = ".sync.json"
_done: set[tuple[str, tuple[str, ...]]] = set()  # syncs finished in this process (url, prefixes)


def kitti_prefixes(split_lines: Iterable[str]) -> tuple[str, ...]:
    """The ``date/drive`` folders a monodepth2-format split names (``2011_09_26/2011_09_26_drive_0001_sync 5 l``)."""
    out = {line.split()[0].strip("/") for line in split_lines if line.strip()}
    return tuple(sorted(out))


def _wanted(rel: str, prefixes: tuple[str, ...]) -> bool:
    if not prefixes or rel.count("/") <= 1:  # files under the root and the date folders: calibration
        return True
    return any(rel == p or rel.startswith(p + "/") for p in prefixes)


def _listing(url: str) -> dict[str, tuple[int, str]]:
    """``{rel: (size, etag)}`` of every object under ``url``."""
    fs, base = filesystem(url)
    try:
        found = fs.find(base, detail=True)
    except FileNotFoundError:
        found = {}
    except store_errors() as exc:
        raise storage_error(url, exc) from None
    out = {}
    for path, info in found.items():
        if info.get("type") == "directory":
            continue
        rel = str(path)[len(base):].lstrip("/")
        out[rel] = (int(info.get("size") or 0), str(info.get("ETag") or info.get("mtime") or ""))
    return out


def sync(url: str, mirror: Path, prefixes: tuple[str, ...] = ()) -> int:
    """Bring ``mirror`` up to date with the objects under ``url`` (restricted to ``prefixes``);
    returns how many files were downloaded."""
    listing = {r: v for r, v in _listing(url).items() if _wanted(r, prefixes)}
    if not listing:
        raise UserError(f"{url}: no dataset files there (an empty or missing prefix)")
    mirror.mkdir(parents=True, exist_ok=True)
    with PartLock(mirror / ".sync.lock", blocking=True):
        record_path = mirror / SYNC_FILE
        record = json.loads(record_path.read_text()) if record_path.is_file() else {}
        todo = [r for r, v in sorted(listing.items()) if record.get(r) != list(v) or not (mirror / r).is_file()]
        fs, base = filesystem(url)
        bar = progress(len(todo), f"fetch {url}", "file")
        try:
            for i, rel in enumerate(todo):
                if ".." in Path(rel).parts:
                    raise UserError(f"{url}/{rel}: an object name that leaves the dataset folder")
                try:
                    write_bytes(mirror / rel, fs.cat_file(f"{base}/{rel}"))
                except store_errors() as exc:
                    raise storage_error(f"{url}/{rel}", exc) from None
                record[rel] = list(listing[rel])
                if i % 200 == 199:
                    write_json(record_path, record)
                bar.update(1)
        finally:
            bar.close()
            write_json(record_path, record)
    return len(todo)


def local_root(spec: DatasetSpec, prefixes: tuple[str, ...] = ()) -> Path:
    """The folder the stages read ``spec`` from: its ``root``, or for a dataset in object storage its
    mirror, synced once per process (and ``prefixes``)."""
    if spec.url is None:
        if spec.root is None:
            raise UserError(f"dataset {spec.name!r} has no root")
        return Path(spec.root)
    mirror = mirror_dir("datasets", spec.url)
    if (spec.url, prefixes) not in _done:
        sync(spec.url, mirror, prefixes)
        _done.add((spec.url, prefixes))
    return mirror


def mirror_of(location: str) -> Path:
    """The local folder a recorded dataset location (a URL or a path) is read from."""
    from jdof_pipe.storage import is_url

    return mirror_dir("datasets", location) if is_url(location) else Path(location)


def split_root(spec: DatasetSpec, split_path: Path | None) -> Path:
    """:func:`local_root` for a stage reading ``split_path`` of ``spec`` (a KITTI raw dataset in object
    storage then fetches only the drives the split names)."""
    prefixes: tuple[str, ...] = ()
    if spec.url is not None and spec.format == "kitti_raw" and split_path is not None:
        prefixes = kitti_prefixes(Path(split_path).read_text().splitlines())
    return local_root(spec, prefixes)
