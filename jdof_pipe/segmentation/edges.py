"""Step 2: Sobel of the smoothed flow, thresholded into an edge map.

Scale: the gradient is in px of flow per px of image, i.e. the 3x3 Sobel response divided by 8
(the Sobel x kernel ``[-1 0 1] (x) [1 2 1]^T`` has absolute weights summing to 8 and answers a unit
ramp with 8).

Combining u and v: a pixel is an *edge* when the largest of the four absolute derivatives
``|du/dx|, |du/dy|, |dv/dx|, |dv/dy|`` reaches the threshold (the max-abs, L-infinity norm of the
flow Jacobian). It is the cheapest combination (no squares or roots) and catches a jump in either
flow component; a step of height ``d`` at angle ``theta`` to the axes reads
``d * max(|cos|, |sin|)``, so diagonal outlines need up to ``sqrt(2)`` more contrast than
axis-aligned ones.

Fast path: each two-channel derivative image goes through ``cv2.convertScaleAbs`` with the scale
``127.5 / (8 * threshold)``, so a derivative at or above the threshold saturates into a byte >= 128
(bit 7 set); OR-ing the two byte images and testing bit 7 of both channels at once (as one uint16)
gives the edge map in four cheap uint8 passes. It agrees with ``gradient >= threshold`` up to
float32 rounding of the scaled value.
"""

from __future__ import annotations

import cv2
import numpy as np

from jdof_pipe.segmentation.workspace import Workspace

SOBEL_NORM = 8.0


def core_mask(smoothed: np.ndarray, threshold: float, ws: Workspace | None = None) -> np.ndarray:
    """The non-edge ("core") pixels of a smoothed flow field.

    smoothed: ``(H, W, 2)`` float32. Returns ``(H, W)`` uint8: 255 where every flow derivative is
    below ``threshold`` px/px, 0 on edges (``ws.core`` when a workspace is given).
    """
    h, w = smoothed.shape[:2]
    ws = Workspace(h, w) if ws is None else ws
    alpha = 127.5 / (SOBEL_NORM * float(threshold))
    cv2.Sobel(smoothed, cv2.CV_32F, 1, 0, dst=ws.grad, ksize=3)
    cv2.convertScaleAbs(ws.grad, dst=ws.abs_x, alpha=alpha)
    cv2.Sobel(smoothed, cv2.CV_32F, 0, 1, dst=ws.grad, ksize=3)
    cv2.convertScaleAbs(ws.grad, dst=ws.abs_y, alpha=alpha)
    cv2.bitwise_or(ws.abs_x, ws.abs_y, dst=ws.abs_x)
    cv2.bitwise_and(ws.abs_x, ws.sign_bit, dst=ws.abs_x)
    both = ws.abs_x.view(np.uint16).reshape(h, w)
    return cv2.compare(both, 0, cv2.CMP_EQ, dst=ws.core)


def flow_gradient(smoothed: np.ndarray) -> np.ndarray:
    """The edge strength that :func:`core_mask` thresholds, for inspection and tests.

    smoothed: ``(H, W, 2)`` float32 -> ``(H, W)`` float32, ``max |d(u, v)/d(x, y)|`` in px/px.
    """
    gx = cv2.Sobel(smoothed, cv2.CV_32F, 1, 0, ksize=3, scale=1.0 / SOBEL_NORM)
    gy = cv2.Sobel(smoothed, cv2.CV_32F, 0, 1, ksize=3, scale=1.0 / SOBEL_NORM)
    return np.maximum(np.abs(gx).max(axis=2), np.abs(gy).max(axis=2))
