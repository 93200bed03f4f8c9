"""Deterministic ``.npz`` files: numpy's own writer stamps the current time into the zip, so the same
arrays would give different bytes on every run. This writer fixes the zip timestamps (and member
order: sorted by name), giving byte-identical files for equal arrays. Files load with
``np.load(path, allow_pickle=False)``; :func:`load_npz` adds a clear error for corrupt files.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Mapping

import numpy as np

from jdof_pipe.errors import UserError

_EPOCH = (1980, 1, 1, 0, 0, 0)


def save_npz(path: str | Path, arrays: Mapping[str, np.ndarray], compress: bool = True) -> None:
    """Write ``arrays`` to ``path`` (members ``<name>.npy``, sorted); no pickled objects allowed."""
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(path, "w", compression=method, allowZip64=True) as zf:
        for name in sorted(arrays):
            arr = np.ascontiguousarray(arrays[name])
            if arr.dtype.hasobject:
                raise ValueError(f"{name}: object arrays are not allowed in npz files")
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_EPOCH)
            info.compress_type = method
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, arr, allow_pickle=False)


def load_npz(path: str | Path) -> dict[str, np.ndarray]:
    """Every array of ``path`` (loaded eagerly); a damaged file is a UserError naming it."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise UserError(f"{path}: npz file not found") from None
    except Exception as exc:  # zipfile, zlib and numpy's header parser raise many types for damaged files
        raise UserError(f"{path}: corrupt npz file ({type(exc).__name__}: {str(exc)[:120]})") from None
