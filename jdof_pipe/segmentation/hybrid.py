"""``segment_motion(mode="hybrid")``: the paper's regions plus what only the ego-motion test sees.

The two modes see different cars (the synthetic demo's per-kind IoUs, ``benchmarks/segment_iou.py
--kinds``): ``paper`` outlines every flow discontinuity, so it finds oncoming and crossing cars but
not a car ahead that keeps about our speed (its flow continues the far background's on three
sides); ``residual`` finds motion no static point can make (crossing, overtaking, a car ahead
pulling away) but never motion along the epipolar lines (oncoming cars), and it leaves static
depth edges in label 0. ``hybrid`` keeps every paper region and adds each residual moving region's
part that the paper left in label 0, when that part still has ``min_area`` px; label 0 stays the
paper's primary region minus those parts.
"""

from __future__ import annotations

import numpy as np

from jdof_pipe.segmentation.regions import MAX_REGIONS, areas, sort_by_area


def combine(paper: np.ndarray, residual: np.ndarray, min_area: float) -> np.ndarray:
    """Union of two label maps ``(H, W)`` uint8 (module docstring) -> ``(H, W)`` uint8 labels, 0 =
    primary, 1..k by decreasing area."""
    extra = np.where(paper == 0, residual, 0).astype(np.uint8)
    gain = areas(extra)
    gain[0] = 0
    new = np.flatnonzero(gain >= max(min_area, 1))[: MAX_REGIONS - 1 - int(paper.max())]
    if new.size == 0:
        return paper
    lut = np.zeros(256, np.uint8)
    lut[new] = np.arange(int(paper.max()) + 1, int(paper.max()) + 1 + new.size, dtype=np.uint8)
    out = np.where(paper == 0, lut[extra], paper).astype(np.uint8)
    primary = np.zeros(256, bool)
    primary[0] = True
    return sort_by_area(out, areas(out), primary=primary)
