"""OpenCV DIS optical flow: no training needed; the cold-start source of the first motion masks."""

from __future__ import annotations

import cv2
import numpy as np

PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


class DisFlow:
    """``flow(cur, nxt) -> (H, W, 2) float32``: forward flow t -> t+1 in pixels (DESIGN §4)."""

    def __init__(self, preset: str = "medium") -> None:
        self._dis = cv2.DISOpticalFlow_create(PRESETS[preset])

    def __call__(self, cur_rgb: np.ndarray, next_rgb: np.ndarray) -> np.ndarray:
        """``cur_rgb``, ``next_rgb``: (H, W, 3) uint8 RGB."""
        a = cv2.cvtColor(cur_rgb, cv2.COLOR_RGB2GRAY)
        b = cv2.cvtColor(next_rgb, cv2.COLOR_RGB2GRAY)
        return self._dis.calc(a, b, None).astype(np.float32, copy=False)
