"""Score a motion segmentation against exact ground truth (the synthetic world's object maps).

Which cars are scored (per frame t):

* *visible moving cars*: moving cars with at least ``min_area`` px in frame t (the same scaled
  minimum area the segmentation uses; anything smaller is dropped by construction);
* *qualifying cars*, the subset whose own motion can show in a flow field: at least ``min_area``
  px and at least :data:`MIN_VISIBLE` of the car visible in both frames (GT flow valid; a pixel
  that leaves the picture or is hidden in t+1 has no correspondence, so no flow method can
  measure it: a car driving out of the picture is not scored), and a median independent motion
  (:mod:`.gt_motion`: ``|GT flow - the flow of a static point at that depth|``) over those pixels
  of at least ``min_motion`` px. The default :data:`MIN_MOTION_PX` = 2 px: the paper's edge test
  (Sobel / 8 >= 0.5 px/px) answers a sharp flow step of ``d`` px with ``d / 2`` px/px, so even
  unsmoothed it needs ``d >= 1`` px, and after the (scaled) mean filters about 2 px; DIS flow errs
  by about a pixel at the demo's size. What the measure does *not* exclude: a car ahead keeping
  the ego speed has a flow of about 0, which is also the flow of a static point at infinity, so
  neither mode can see it; yet it scores the static flow at its true depth (a few px when near
  or when the ego car is fast). Such cars qualify and count as misses (the benchmark's
  ``--kinds`` column ``lead`` shows them).

A car's IoU is its best IoU with any single dynamic region (label > 0); a car left in label 0
scores 0.

*Static kept* (the acceptance's "the static background stays label 0"): per frame, the fraction
of static pixels (everything that is not a moving car: the static world, sky, parked cars) that
carry label 0. The bar is a mean over frames of at least :data:`STATIC_TARGET`; the share of
frames reaching it is reported too. Moving cars, qualifying or not, count neither way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jdof_pipe.segmentation.segment import effective_min_area

MIN_MOTION_PX = 2.0
MIN_VISIBLE = 0.5
STATIC_TARGET = 0.9


@dataclass(frozen=True)
class CarScore:
    """One moving car in one frame: ``area`` px in frame t, ``visible`` px also visible in t+1,
    ``motion`` median independent motion (px) over those, ``iou`` best single-region IoU,
    ``qualifies`` (module docstring)."""

    oid: int
    area: int
    visible: int
    motion: float
    iou: float
    qualifies: bool


def moving_mask(obj: np.ndarray, moving_ids: set[int] | frozenset[int]) -> np.ndarray:
    """``(H, W)`` bool: pixels of moving objects in the uint16 object-id map ``obj``."""
    return np.isin(obj, sorted(moving_ids)) if moving_ids else np.zeros(obj.shape, bool)


def best_iou(labels: np.ndarray, mask: np.ndarray, region_area: np.ndarray | None = None) -> float:
    """Best IoU of ``mask`` ``(H, W)`` bool with one region of ``labels`` ``(H, W)`` (label > 0 only)."""
    area = np.bincount(labels.ravel(), minlength=256) if region_area is None else region_area
    inter = np.bincount(labels[mask], minlength=area.size)
    inter[0] = 0
    if not inter.any():
        return 0.0
    iou = inter / (area + int(mask.sum()) - inter)
    return float(iou.max())


def score_cars(labels: np.ndarray, obj: np.ndarray, moving_ids: set[int] | frozenset[int],
               motion: np.ndarray, valid: np.ndarray, min_area: float | None = None,
               min_motion: float = MIN_MOTION_PX) -> list[CarScore]:
    """Score every visible moving car (module docstring) in one frame.

    labels ``(H, W)`` uint8 (``segment_motion``), obj ``(H, W)`` object ids, motion ``(H, W)``
    independent motion px (:func:`.gt_motion.independent_motion`), valid ``(H, W)`` bool (GT flow
    valid); min_area px at 352 x 1216 (None = 3000), scaled like the segmentation's.
    """
    floor = effective_min_area(labels.shape, min_area)
    area = np.bincount(labels.ravel(), minlength=256)
    out = []
    for oid in sorted(moving_ids):
        o = obj == oid
        n = int(o.sum())
        if n < floor:
            continue
        seen = o & valid
        k = int(seen.sum())
        med = float(np.median(motion[seen])) if k else 0.0
        out.append(CarScore(oid=int(oid), area=n, visible=k, motion=med, iou=best_iou(labels, o, area),
                            qualifies=k >= floor and k >= MIN_VISIBLE * n and med >= min_motion))
    return out


def static_kept(labels: np.ndarray, obj: np.ndarray, moving_ids: set[int] | frozenset[int]) -> float:
    """Fraction of static pixels (not a moving car) labelled 0 (the primary region); 1.0 if none."""
    static = ~moving_mask(obj, moving_ids)
    return float((labels[static] == 0).mean()) if static.any() else 1.0
