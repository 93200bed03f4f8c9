"""Scratch buffers reused across calls (per thread, for the last image size seen).

Allocating fresh multi-MB arrays on every frame costs page faults comparable to a filter pass;
``segment_motion`` is called once per frame on same-sized flows, so the intermediates live here.
Results handed to callers are never these buffers.
"""

from __future__ import annotations

import threading

import numpy as np

_local = threading.local()


class Workspace:
    """Intermediates of the paper pipeline for an ``(H, W)`` image."""

    def __init__(self, h: int, w: int) -> None:
        self.shape = (h, w)
        self.smoothed = np.empty((h, w, 2), np.float32)  # mean-filtered flow
        self.grad = np.empty((h, w, 2), np.float32)      # one Sobel derivative at a time
        self.abs_x = np.empty((h, w, 2), np.uint8)       # scaled |d/dx|, saturated
        self.abs_y = np.empty((h, w, 2), np.uint8)       # scaled |d/dy|, saturated
        self.core = np.empty((h, w), np.uint8)            # 255 = not an edge
        self.sign_bit = np.full((h, w, 2), 0x80, np.uint8)


def workspace(h: int, w: int) -> Workspace:
    """This thread's buffers for an ``h x w`` image (reallocated when the size changes)."""
    ws = getattr(_local, "ws", None)
    if ws is None or ws.shape != (h, w):
        ws = _local.ws = Workspace(h, w)
    return ws
