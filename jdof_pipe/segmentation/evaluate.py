"""Score a motion segmentation against exact ground truth (the synthetic world's object maps).

For each moving object visible with at least ``min_area`` pixels (the same scaled minimum area the
segmentation uses), its IoU is the best IoU with any single dynamic region (label > 0). The static
score is the fraction of static pixels (object id 0 or a parked car) that stay label 0.
"""

from __future__ import annotations

import numpy as np

from jdof_pipe.segmentation.segment import effective_min_area


def moving_mask(obj: np.ndarray, moving_ids: set[int]) -> np.ndarray:
    """``(H, W)`` bool: pixels of moving objects in the uint16 object-id map ``obj``."""
    return np.isin(obj, sorted(moving_ids)) if moving_ids else np.zeros(obj.shape, bool)


def object_ious(labels: np.ndarray, obj: np.ndarray, moving_ids: set[int], min_area: float | None = None) -> list[float]:
    """Best single-region IoU of each sufficiently visible moving object."""
    floor = effective_min_area(labels.shape, min_area)
    out = []
    for oid in sorted(moving_ids):
        o = obj == oid
        area = int(o.sum())
        if area < floor:
            continue
        best = 0.0
        for r in np.unique(labels[o]):
            if r == 0:
                continue
            reg = labels == r
            inter = int((reg & o).sum())
            best = max(best, inter / int((reg | o).sum()))
        out.append(best)
    return out


def static_kept(labels: np.ndarray, obj: np.ndarray, moving_ids: set[int]) -> float:
    """Fraction of static pixels labelled 0 (the primary region)."""
    static = ~moving_mask(obj, moving_ids)
    return float((labels[static] == 0).mean()) if static.any() else 1.0
