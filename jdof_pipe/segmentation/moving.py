"""Per-pixel moving / static decisions -> motion regions (the cleanup of the ``residual`` and ``rigid`` modes).

The decisions are made on the labelling grid (``block x block`` pixel means of the flows,
:func:`grid_mean`; per pixel for ``block = 1``). Then:

1. a 5x5 majority vote (median filter of the decisions) removes speckle and keeps outlines where
   they are;
2. a morphological closing with a disk of about ``bridge`` px closes small gaps inside a moving
   object (dark windows, flat panels);
3. the 8-connected moving components and the 8-connected static components are labelled (at
   most 127 of each), regions under the minimum area merge into their neighbours
   (:func:`.regions.drop_small`);
4. every static component becomes label 0 (one rigid motion, connected or not) and the moving
   ones 1..k by decreasing area.
"""

from __future__ import annotations

import cv2
import numpy as np

from jdof_pipe.segmentation.fill import UNLABELLED, fill_unlabelled
from jdof_pipe.segmentation.regions import MAX_REGIONS, areas, components, drop_small, sort_by_area, upsample

VOTE = 5  # majority filter (on the labelling grid) over the per-pixel moving / static decisions


def grid_mean(a: np.ndarray, block: int) -> np.ndarray:
    """``(H, W, C)`` float32 -> its ``block x block`` means ``(ceil(H / block), ceil(W / block), C)``
    (a partial last block replicates the border); ``a`` itself for ``block = 1``."""
    if block == 1:
        return a
    h, w = a.shape[:2]
    ph, pw = -h % block, -w % block
    padded = cv2.copyMakeBorder(a, 0, ph, 0, pw, cv2.BORDER_REPLICATE) if ph or pw else a
    return cv2.resize(padded, ((w + pw) // block, (h + ph) // block), interpolation=cv2.INTER_AREA)


def moving_labels(moving: np.ndarray, min_area: float, bridge: float, block: int,
                  shape: tuple[int, int]) -> np.ndarray:
    """Moving decisions on the labelling grid -> ``(H, W)`` uint8 labels (module docstring).

    moving: ``(h, w)`` bool or uint8 {0, 255} on the ``block`` grid of an image of ``shape = (H, W)``;
    min_area and bridge in px of that image. Returns 0 = static, 1..k moving regions by area.
    """
    grid = np.where(moving, np.uint8(255), np.uint8(0)).astype(np.uint8)
    grid = cv2.medianBlur(grid, VOTE)
    r = int(round(bridge / (2 * block)))
    if r > 0:
        grid = cv2.morphologyEx(grid, cv2.MORPH_CLOSE, cv2.getStructuringElement(
            cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)), borderType=cv2.BORDER_REPLICATE)
    half = MAX_REGIONS // 2
    static_lab = components(cv2.bitwise_not(grid), max_regions=half)
    moving_lab = components(grid, max_regions=MAX_REGIONS - half)
    lab = static_lab.copy()
    is_moving = moving_lab != UNLABELLED
    lab[is_moving] = moving_lab[is_moving] + half  # static 0..126, moving 127..254
    lab = fill_unlabelled(lab)  # components beyond the caps
    lab, area = drop_small(lab, areas(lab), min_area / block**2)
    lab, cropped = upsample(sort_by_area(lab, area, primary=np.arange(256) < half), block, shape)
    return sort_by_area(lab, areas(lab), primary=np.arange(256) == 0) if cropped else lab
