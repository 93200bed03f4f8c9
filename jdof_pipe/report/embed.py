"""Images inside the HTML page: RGB arrays and PNG files as base64 ``data:`` URIs (no external files)."""

from __future__ import annotations

import base64
import html
from pathlib import Path

import cv2
import numpy as np


def fit_width(rgb: np.ndarray, max_width: int) -> np.ndarray:
    """``rgb (H, W, 3)`` scaled down (INTER_AREA) to at most ``max_width`` columns."""
    h, w = rgb.shape[:2]
    if w <= max_width:
        return rgb
    return cv2.resize(rgb, (max_width, max(1, round(h * max_width / w))), interpolation=cv2.INTER_AREA)


def png_bytes(rgb: np.ndarray) -> bytes:
    """``(H, W, 3)`` uint8 RGB (or ``(H, W)`` grey) encoded as PNG (deterministic bytes)."""
    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR) if rgb.ndim == 3 else rgb
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img))
    if not ok:
        raise ValueError(f"cannot encode an image of shape {rgb.shape} as PNG")
    return buf.tobytes()


def data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def img_tag(rgb: np.ndarray, alt: str, max_width: int = 640, min_width: int = 256) -> str:
    """An ``<img>`` holding ``rgb`` (scaled down to ``max_width``) as an embedded PNG; a small image
    is shown enlarged by an integer factor to at least ``min_width`` (the PNG keeps its pixels)."""
    small = fit_width(rgb, max_width)
    h, w = small.shape[:2]
    zoom = max(1, -(-min_width // w)) if w < min_width else 1
    return (f'<img src="{data_uri(png_bytes(small))}" alt="{html.escape(alt)}" '
            f'width="{w * zoom}" height="{h * zoom}">')


def file_img_tag(path: Path, alt: str) -> str:
    """An ``<img>`` embedding the PNG file ``path`` as it is."""
    return f'<img class="wide" src="{data_uri(Path(path).read_bytes())}" alt="{html.escape(alt)}">'
