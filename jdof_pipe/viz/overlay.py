"""Label maps drawn over frames, and panels laid side by side."""

from __future__ import annotations

import cv2
import numpy as np

from jdof_pipe.segmentation.regions import IGNORE


def label_colors(n: int) -> np.ndarray:
    """``(n, 3)`` uint8 RGB: label 0 (primary, static) grey, dynamic labels distinct saturated hues."""
    cols = [(128, 128, 128)]
    for i in range(1, n):
        hue = int((i * 47) % 180)
        hsv = np.uint8([[[hue, 230, 255]]])
        cols.append(tuple(int(c) for c in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0]))
    return np.array(cols, dtype=np.uint8)


def overlay_labels(rgb: np.ndarray, labels: np.ndarray, alpha: float = 0.5) -> np.ndarray:
    """``rgb (H, W, 3)`` uint8 blended with the colour of ``labels (H, W)`` (pixels of no region,
    :data:`~jdof_pipe.segmentation.regions.IGNORE`, black); region outlines in white."""
    colors = label_colors(int(labels.max()) + 1)
    if len(colors) > IGNORE:
        colors[IGNORE] = 0
    tint = colors[labels]
    out = (rgb.astype(np.float32) * (1 - alpha) + tint.astype(np.float32) * alpha).round().astype(np.uint8)
    edges = cv2.morphologyEx(labels.astype(np.uint8), cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    out[edges] = 255
    return out


def side_by_side(panels: list[np.ndarray], gap: int = 4) -> np.ndarray:
    """Concatenate ``(H, W_i, 3)`` uint8 panels horizontally (resized to a common height)."""
    h = max(p.shape[0] for p in panels)
    out = []
    for i, p in enumerate(panels):
        if p.shape[0] != h:
            p = cv2.resize(p, (round(p.shape[1] * h / p.shape[0]), h), interpolation=cv2.INTER_NEAREST)
        out.append(p)
        if i < len(panels) - 1:
            out.append(np.full((h, gap, 3), 255, np.uint8))
    return np.concatenate(out, axis=1)
