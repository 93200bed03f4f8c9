"""Assign unlabelled pixels to the nearest labelled region by geodesic growth.

Labels are uint8 with :data:`UNLABELLED` (255) as the hole marker; every round grows each region by
one pixel into the holes (3x3 min-filter, alternating square and cross neighbourhoods, so distances
approximate the Euclidean metric by an octagon). A hole pixel thus joins the region it is closest
to *through holes*; when two regions reach it in the same round the smaller label wins. Each round
is three cheap uint8 passes (erode, masked copy, compare), so an outline band ``2 r`` px wide costs
about ``r`` rounds.
"""

from __future__ import annotations

import cv2
import numpy as np

UNLABELLED = 255

_SQUARE = np.ones((3, 3), np.uint8)
_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


def fill_unlabelled(labels: np.ndarray, fallback: int = 0, max_rounds: int = 100_000) -> np.ndarray:
    """Fill every :data:`UNLABELLED` pixel of ``labels`` in place and return it.

    labels: ``(H, W)`` uint8. Holes no region can reach (an image without any label) get
    ``fallback``.
    """
    holes = cv2.compare(labels, UNLABELLED, cv2.CMP_EQ)
    left = cv2.countNonZero(holes)
    grown = np.empty_like(labels)
    stalled = 0
    for i in range(max_rounds):
        if left == 0:
            return labels
        cv2.erode(labels, _CROSS if i % 2 else _SQUARE, dst=grown, borderType=cv2.BORDER_REPLICATE)
        cv2.copyTo(grown, holes, labels)
        cv2.compare(labels, UNLABELLED, cv2.CMP_EQ, dst=holes)
        now = cv2.countNonZero(holes)
        stalled = stalled + 1 if now == left else 0
        if stalled == 2:  # neither neighbourhood reached a hole: nothing left to grow from
            break
        left = now
    labels[holes > 0] = fallback
    return labels
