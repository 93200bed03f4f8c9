"""Load a triplet's three frames at the working size: read, check, crop, resize.

Every problem a user's data can cause (a missing, zero-byte or corrupt image; frames of different
sizes within one triplet) is a :class:`UserError` naming the file and the sample key.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from jdof_pipe.data.triplet import Triplet
from jdof_pipe.errors import UserError


def read_rgb(path: str | Path, key: str = "") -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB; a missing or undecodable file is a UserError."""
    p = Path(path)
    where = f"{p}" + (f" (sample {key})" if key else "")
    try:
        data = np.fromfile(p, dtype=np.uint8)
    except FileNotFoundError:
        raise UserError(f"{where}: image not found") from None
    except OSError as exc:
        raise UserError(f"{where}: cannot read image ({exc.strerror})") from None
    if data.size == 0:
        raise UserError(f"{where}: empty image file (0 bytes)")
    img = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if img is None:
        raise UserError(f"{where}: corrupt or unsupported image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def to_working_size(img: np.ndarray, crop_box: tuple[int, int, int, int], size: tuple[int, int]) -> np.ndarray:
    """Crop ``img`` to ``(left, top, right, bottom)`` then resize to ``size = (w, h)`` (INTER_AREA)."""
    left, top, right, bottom = crop_box
    img = img[top:bottom, left:right]
    if (img.shape[1], img.shape[0]) == tuple(size):
        return np.ascontiguousarray(img)
    return cv2.resize(img, tuple(size), interpolation=cv2.INTER_AREA)


def load_triplet(t: Triplet) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(prev, cur, next)``, each ``(h, w, 3)`` uint8 RGB at ``t.size``."""
    frames = [read_rgb(p, t.key) for p in (t.prev, t.cur, t.next)]
    sizes = {(f.shape[1], f.shape[0]) for f in frames}
    if len(sizes) != 1:
        raise UserError(f"sample {t.key}: frames of different sizes {sorted(sizes)} ({t.prev}, {t.cur}, {t.next})")
    (size,) = sizes
    if size != tuple(t.orig_size):
        raise UserError(f"sample {t.key}: frame size {size} differs from the calibrated size {tuple(t.orig_size)} ({t.cur})")
    return tuple(to_working_size(f, t.crop_box, t.size) for f in frames)  # type: ignore[return-value]
