"""predict's inputs in object storage: an fsspec URL of an image, a video or a folder (a prefix) is
downloaded into a temporary folder under the same name before :func:`collect_inputs` reads it, so
outputs are named as for a local copy."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from jdof_pipe.errors import UserError
from jdof_pipe.storage import filesystem, is_url, local_path, storage_error, store_errors


def localise(inputs: Sequence[str], folder: Path) -> list[str]:
    """``inputs`` with each URL replaced by a local copy under ``folder`` (paths pass through)."""
    out: list[str] = []
    for i, item in enumerate(inputs):
        if not is_url(item):
            out.append(local_path(item))
            continue
        fs, path = filesystem(item)
        dest = folder / f"{i:03d}" / (path.rstrip("/").rsplit("/", 1)[-1] or "input")
        dest.parent.mkdir(parents=True, exist_ok=True)
        try:
            if fs.isdir(path):
                files = [f for f in fs.find(path) if not f.endswith("/")]
                if not files:
                    raise UserError(f"{item}: an empty prefix on the store")
                for f in files:
                    target = dest / f[len(path):].lstrip("/")
                    target.parent.mkdir(parents=True, exist_ok=True)
                    fs.get_file(f, str(target))
            elif fs.exists(path):
                fs.get_file(path, str(dest))
            else:
                raise UserError(f"{item}: no such object or prefix on the store")
        except store_errors() as exc:
            raise storage_error(item, exc) from None
        out.append(str(dest))
    return out
