"""Segment ``mode: oracle``: the exact masks of the synthetic world, an upper bound for experiments.

Each object whose own motion is at least :data:`jdof_pipe.segmentation.quality.VISIBLE_PX` (the
objects the mask-quality headline counts, :mod:`.sample_gt`) becomes one dynamic region, 1..k by
decreasing area; everything else is the static region 0. No flow decides them (the segment stage
still warps them by the flow for frame t+1, as in every mode): the labels are what a perfect
segmentation would give, so a training on them measures how much the masks themselves can buy
(recall and precision 1 by construction). Only shards of the ``synth`` stage's world have
the ground truth it needs.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from jdof_pipe.segmentation.quality import VISIBLE_PX
from jdof_pipe.segmentation.regions import areas, sort_by_area


def oracle_labels(obj: np.ndarray, motion: Mapping[int, float], min_motion: float = VISIBLE_PX) -> np.ndarray:
    """obj ``(H, W)`` int object ids (0 = static world), motion ``{id: own motion px}`` of the moving
    ones -> ``(H, W)`` uint8 labels: 0 static, 1..k the objects with motion >= ``min_motion`` by area."""
    moving = sorted(int(o) for o, m in motion.items() if m >= min_motion)[:254]
    lut = np.zeros(int(max(obj.max(initial=0), max(moving, default=0))) + 1, np.uint8)
    lut[moving] = np.arange(1, len(moving) + 1, dtype=np.uint8)
    lab = lut[np.clip(obj, 0, lut.size - 1)]
    primary = np.zeros(256, bool)
    primary[0] = True
    return sort_by_area(lab, areas(lab), primary=primary)
