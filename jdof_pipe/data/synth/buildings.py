"""Procedural buildings along a wall: which building a wall coordinate falls in, and its style.

A wall is split into buildings about ``PITCH`` metres long with jittered boundaries; each
building's height, palette colour, floor height and window grid come from hashes of its index, so
the street is unbounded and needs no stored list. Coordinates: ``a`` = metres along the wall.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jdof_pipe.data.synth.noise import hash01

PITCH = 12.0
JITTER = 5.0  # boundary jitter (< PITCH / 2 keeps boundaries ordered)
MIN_HEIGHT, MAX_HEIGHT = 5.0, 22.0

PALETTE = np.array([
    [0.78, 0.72, 0.62], [0.62, 0.36, 0.28], [0.70, 0.70, 0.68], [0.88, 0.86, 0.80],
    [0.85, 0.78, 0.55], [0.50, 0.42, 0.36], [0.60, 0.66, 0.70], [0.74, 0.56, 0.44],
], dtype=np.float32)


def boundary(i: np.ndarray, seed: int) -> np.ndarray:
    """Start coordinate of building ``i``."""
    return i * PITCH + JITTER * (hash01(seed, i) - 0.5)


def locate(a: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(index int64, local coordinate from its start, its length)`` for coordinates ``a``."""
    i0 = np.floor(a / PITCH).astype(np.int64)
    idx = np.where(a < boundary(i0, seed), i0 - 1, np.where(a >= boundary(i0 + 1, seed), i0 + 1, i0))
    start = boundary(idx, seed)
    return idx, a - start, boundary(idx + 1, seed) - start


def height(idx: np.ndarray, seed: int) -> np.ndarray:
    """Building heights (m) for building indices."""
    return MIN_HEIGHT + (MAX_HEIGHT - MIN_HEIGHT) * hash01(seed + 1, idx) ** 1.5


def height_at(a: np.ndarray, seed: int) -> np.ndarray:
    """Wall height (m) at wall coordinates ``a``."""
    return height(locate(a, seed)[0], seed)


@dataclass(frozen=True)
class Style:
    """Per-pixel building style arrays ``(N,)`` (``color`` is ``(N, 3)``)."""

    color: np.ndarray
    floor: np.ndarray      # floor height (m)
    column: np.ndarray     # window column pitch (m)
    win_w: np.ndarray      # window width (m)
    win_h: np.ndarray      # window height (m)
    window_tint: np.ndarray  # 0..1 darkness variation of glass
    shop: np.ndarray       # bool: ground floor has a shop window band


def style(idx: np.ndarray, seed: int) -> Style:
    """Style of buildings ``idx (N,)``."""
    h = [hash01(seed + 10 + j, idx) for j in range(7)]
    color = PALETTE[(h[0] * len(PALETTE)).astype(np.int64) % len(PALETTE)]
    color = color * (0.85 + 0.3 * h[1][:, None]).astype(np.float32)
    column = 2.0 + 1.4 * h[3]
    return Style(
        color=np.clip(color, 0.0, 1.0).astype(np.float32), floor=2.9 + 0.7 * h[2], column=column,
        win_w=column * (0.4 + 0.25 * h[4]), win_h=1.2 + 0.5 * h[5], window_tint=h[6].astype(np.float32),
        shop=h[4] > 0.5,
    )
