"""Loss curves drawn to a PNG with OpenCV (no plotting library): one panel per loss term.

Each panel shows the per-step values (grey), their moving average (colour), the y range, and a
vertical line wherever the mask entry changes (a mask refresh).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

PANEL = (260, 480)  # (H, W) of one panel
MARGIN = (28, 56, 24, 12)  # top, left, bottom, right
COLOURS = [(200, 90, 30), (40, 140, 40), (30, 60, 200), (150, 40, 150), (20, 150, 180)]


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over ``window`` values: ``(N,) -> (N,)`` (shorter windows at the start)."""
    c = np.cumsum(np.concatenate(([0.0], values)))
    idx = np.arange(1, len(values) + 1)
    lo = np.maximum(0, idx - window)
    return (c[idx] - c[lo]) / (idx - lo)


def _panel(name: str, steps: np.ndarray, values: np.ndarray, changes: Sequence[float], colour: tuple) -> np.ndarray:
    h, w = PANEL
    top, left, bottom, right = MARGIN
    img = np.full((h, w, 3), 255, np.uint8)
    x0, x1, y0, y1 = left, w - right, h - bottom, top
    cv2.rectangle(img, (x0, y1), (x1, y0), (0, 0, 0), 1)
    finite = np.isfinite(values)
    if finite.any():
        lo, hi = float(values[finite].min()), float(values[finite].max())
        hi = hi if hi > lo else lo + 1e-9
        s_lo, s_hi = float(steps.min()), float(max(steps.max(), steps.min() + 1))

        def pts(v: np.ndarray) -> np.ndarray:
            px = x0 + (steps - s_lo) / (s_hi - s_lo) * (x1 - x0)
            py = y0 - (np.nan_to_num(v, nan=lo) - lo) / (hi - lo) * (y0 - y1)
            return np.stack((px, py), 1).round().astype(np.int32).reshape(-1, 1, 2)

        for c in changes:
            cx = int(round(x0 + (c - s_lo) / (s_hi - s_lo) * (x1 - x0)))
            cv2.line(img, (cx, y1), (cx, y0), (170, 170, 255), 1)
        cv2.polylines(img, [pts(values)], False, (190, 190, 190), 1, cv2.LINE_AA)
        smooth = moving_average(np.nan_to_num(values, nan=lo), max(1, len(values) // 20))
        cv2.polylines(img, [pts(smooth)], False, colour, 2, cv2.LINE_AA)
        for text, y in ((f"{hi:.4g}", y1 + 10), (f"{lo:.4g}", y0)):
            cv2.putText(img, text, (2, y), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, f"step {int(s_lo)}..{int(s_hi)}", (x0, h - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                    (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, name, (x0, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def draw_curves(rows: Sequence[dict[str, Any]], path: Path, terms: Sequence[str]) -> np.ndarray:
    """Write ``path`` (PNG) with a panel per term (two columns); returns the image ``(H, W, 3)`` BGR."""
    steps = np.array([r["step"] for r in rows], dtype=np.float64)
    masks = [r.get("mask_entry", "") for r in rows]
    changes = [steps[i] for i in range(1, len(rows)) if masks[i] != masks[i - 1]]
    panels = [_panel(t, steps, np.array([r[t] for r in rows], dtype=np.float64), changes,
                     COLOURS[i % len(COLOURS)]) for i, t in enumerate(terms)]
    if len(panels) % 2:
        panels.append(np.full_like(panels[0], 255))
    grid = np.vstack([np.hstack(panels[i:i + 2]) for i in range(0, len(panels), 2)])
    if not cv2.imwrite(str(path), grid):
        raise OSError(f"{path}: cv2.imwrite failed")
    return grid
