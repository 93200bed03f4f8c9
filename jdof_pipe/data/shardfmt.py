"""The triplet sample format inside a shard: member names, encoding and decoding of one sample.

A sample with key ``k`` is five tar members, in this order (webdataset convention: the sample key
is the member's basename up to its first dot, the rest is the field name)::

    k.prev.jpg  k.cur.jpg  k.next.jpg   frames t-1, t, t+1: RGB, (H, W, 3) uint8 before encoding
    k.K.npy                             intrinsics at the stored size, float32 (3, 3), ``np.save``
    k.meta.json                         a JSON object (sorted keys, compact)

With ``image_format="png"`` the frames are ``k.prev.png`` ... instead (lossless). JPEG and PNG are
encoded with OpenCV, which stores BGR: the frames are converted from RGB on the way in and decoded
straight to RGB on the way out. Keys are ``[A-Za-z0-9_-]{1,80}``: no dots (webdataset would split
there), no path separators, short enough for a plain USTAR header. (webdataset lowercases field
names: its readers see ``k.npy`` for ``K.npy``.)
"""

from __future__ import annotations

import io
import json
import re
from dataclasses import dataclass
from typing import Any, Mapping

import cv2
import numpy as np

from jdof_pipe.errors import UserError

FRAMES: tuple[str, ...] = ("prev", "cur", "next")
IMAGE_FORMATS: tuple[str, ...] = ("jpg", "png")
KEY_RE = re.compile(r"[A-Za-z0-9_-]{1,80}")
PNG_COMPRESSION = 3


@dataclass(frozen=True)
class TripletSample:
    """One training sample before encoding.

    ``prev``/``cur``/``next``: (H, W, 3) uint8 RGB, all the same size; ``K``: (3, 3) intrinsics for
    that size; ``meta``: JSON-serialisable provenance (drive, frame index, original size ...).
    """

    key: str
    prev: np.ndarray
    cur: np.ndarray
    next: np.ndarray
    K: np.ndarray
    meta: Mapping[str, Any]


def validate_key(key: str) -> str:
    """Return ``key`` if it is a valid sample key, else raise :class:`UserError` naming it."""
    if not isinstance(key, str) or KEY_RE.fullmatch(key) is None:
        raise UserError(
            f"bad sample key {key!r}: keys must be 1-80 characters of [A-Za-z0-9_-] "
            "(no dots, slashes or '..'; webdataset splits a member name at its first dot)"
        )
    return key


def member_exts(image_format: str = "jpg") -> tuple[str, ...]:
    """The five field names of a sample, in member order, e.g. ``("prev.jpg", ..., "meta.json")``."""
    if image_format not in IMAGE_FORMATS:
        raise UserError(f"bad image_format {image_format!r}: expected one of {IMAGE_FORMATS}")
    return tuple(f"{f}.{image_format}" for f in FRAMES) + ("K.npy", "meta.json")


def _encode_image(key: str, name: str, rgb: np.ndarray, image_format: str, quality: int) -> bytes:
    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        desc = f"{rgb.dtype} {rgb.shape}" if isinstance(rgb, np.ndarray) else type(rgb).__name__
        raise UserError(f"sample {key!r}: frame {name!r} must be (H, W, 3) uint8 RGB, got {desc}")
    bgr = np.ascontiguousarray(rgb[:, :, ::-1])
    if image_format == "jpg":
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    else:
        ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION])
    if not ok:
        raise RuntimeError(f"cv2 failed to encode frame {name!r} of sample {key!r}")
    return buf.tobytes()


def encode_sample(
    sample: TripletSample, image_format: str = "jpg", jpeg_quality: int = 95
) -> list[tuple[str, bytes]]:
    """Encode one sample to its tar members ``[(f"{key}.{ext}", data), ...]`` in member order."""
    key = validate_key(sample.key)
    exts = member_exts(image_format)
    if not 1 <= int(jpeg_quality) <= 100:
        raise UserError(f"bad jpeg_quality {jpeg_quality!r}: expected 1..100")
    frames = (sample.prev, sample.cur, sample.next)
    data = [_encode_image(key, n, f, image_format, jpeg_quality) for n, f in zip(FRAMES, frames)]
    shapes = {f.shape for f in frames}
    if len(shapes) != 1:
        raise UserError(f"sample {key!r}: prev/cur/next differ in shape: {sorted(map(str, shapes))}")
    K = np.asarray(sample.K, dtype=np.float32)
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise UserError(f"sample {key!r}: K must be a finite (3, 3) matrix, got shape {K.shape}")
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(K), allow_pickle=False)
    data.append(buf.getvalue())
    try:
        meta = json.dumps(dict(sample.meta), sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as e:
        raise UserError(f"sample {key!r}: meta is not JSON-serialisable: {e}") from None
    data.append(meta.encode("utf-8"))
    return [(f"{key}.{ext}", d) for ext, d in zip(exts, data)]


def decode_image(data: bytes | memoryview, where: str) -> np.ndarray:
    """JPEG/PNG bytes -> (H, W, 3) uint8 RGB; ``where`` names the file and member for errors."""
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR_RGB)
    if img is None:
        raise UserError(f"{where}: not a decodable image (corrupt or truncated)")
    return img


def _npy_header() -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.zeros((3, 3), dtype="<f4"), allow_pickle=False)
    return buf.getvalue()[:-36]


K_NPY_HEADER = _npy_header()  # what np.save writes before a little-endian float32 (3, 3)


def decode_K(data: bytes | memoryview, where: str) -> np.ndarray:
    """``K.npy`` bytes -> (3, 3) float32 (loaded with ``allow_pickle=False``).

    Fast path: the exact header this module writes, then 36 bytes of data; else ``np.load``."""
    n = len(K_NPY_HEADER)
    if len(data) == n + 36 and data[:n] == K_NPY_HEADER:
        return np.frombuffer(data, dtype="<f4", count=9, offset=n).reshape(3, 3).copy()
    try:
        K = np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise UserError(f"{where}: not a readable .npy: {e}") from None
    if K.shape != (3, 3) or K.dtype != np.float32:
        raise UserError(f"{where}: expected float32 (3, 3), got {K.dtype} {K.shape}")
    return K


def decode_meta(data: bytes | memoryview, where: str) -> dict[str, Any]:
    """``meta.json`` bytes -> dict."""
    try:
        meta = json.loads(bytes(data).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UserError(f"{where}: not valid JSON: {e}") from None
    if not isinstance(meta, dict):
        raise UserError(f"{where}: expected a JSON object, got {type(meta).__name__}")
    return meta
