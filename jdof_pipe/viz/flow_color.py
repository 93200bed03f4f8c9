"""Optical flow as colour: hue = direction, saturation = magnitude (the Middlebury-style wheel).

The wheel has 55 hues in six bands (red-yellow 15, yellow-green 6, green-cyan 4, cyan-blue 11,
blue-magenta 13, magenta-red 6); magnitude is normalised by ``max_flow`` (default: the largest
magnitude in the image), so zero flow is white.
"""

from __future__ import annotations

import numpy as np

_BANDS = ((15, (255, 0, 0), (255, 255, 0)), (6, (255, 255, 0), (0, 255, 0)), (4, (0, 255, 0), (0, 255, 255)),
          (11, (0, 255, 255), (0, 0, 255)), (13, (0, 0, 255), (255, 0, 255)), (6, (255, 0, 255), (255, 0, 0)))


def color_wheel() -> np.ndarray:
    """``(55, 3)`` float RGB in [0, 1]: the wheel's hues in order."""
    rows = []
    for n, a, b in _BANDS:
        t = np.arange(n)[:, None] / n
        rows.append((1 - t) * np.array(a) + t * np.array(b))
    return np.concatenate(rows) / 255.0


def flow_to_rgb(flow: np.ndarray, max_flow: float | None = None) -> np.ndarray:
    """``flow (H, W, 2)`` px -> ``(H, W, 3)`` uint8 RGB."""
    u, v = flow[..., 0].astype(np.float64), flow[..., 1].astype(np.float64)
    mag = np.hypot(u, v)
    scale = max_flow if max_flow else max(float(mag.max()), 1e-6)
    rad = np.clip(mag / scale, 0, 1)
    wheel = color_wheel()
    n = len(wheel)
    angle = np.arctan2(-v, -u) / np.pi  # in [-1, 1]
    fk = (angle + 1) / 2 * (n - 1)
    k0 = np.floor(fk).astype(int)
    k1 = (k0 + 1) % n
    f = (fk - k0)[..., None]
    col = (1 - f) * wheel[k0] + f * wheel[k1]
    col = 1 - rad[..., None] * (1 - col)  # saturation grows with magnitude
    return (col * 255).round().astype(np.uint8)
