"""Benchmark scoring (``benchmarks/segment_iou.py``, ``tests/test_segmentation_synth.py``): a motion
segmentation against the synthetic world's exact ground truth, per car and frame, and over a whole
world per flow source and mode (:func:`score_world`). Not part of the library: the segment stage's
own mask quality is :mod:`jdof_pipe.segmentation.quality`.

Which cars are scored (per frame t):

* *visible moving cars*: moving cars with at least ``min_area`` px in frame t (the same scaled
  minimum area the segmentation uses; anything smaller is dropped by construction);
* *qualifying cars*, the subset whose own motion can show in a flow field: at least ``min_area``
  px and at least :data:`MIN_VISIBLE` of the car visible in both frames (GT flow valid; a pixel
  that leaves the picture or is hidden in t+1 has no correspondence, so no flow method can
  measure it: a car driving out of the picture is not scored), and a median independent motion
  (:mod:`jdof_pipe.segmentation.gt_motion`: ``|GT flow - the flow of a static point at that depth|``) over those pixels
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

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jdof_pipe.segmentation.gt_motion import independent_motion
from jdof_pipe.segmentation.segment import effective_min_area, segment_motion
from jdof_pipe.segmentation.synth_frames import SynthFrame, synth_frames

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


# -- a whole world --------------------------------------------------------------------------------
FlowSource = Callable[[SynthFrame], np.ndarray]


@dataclass
class Tally:
    """All scores of one (flow source, mode): ``cars`` as ``(kind, CarScore)``, ``kept`` per frame."""

    cars: list[tuple[str, CarScore]] = field(default_factory=list)
    kept: list[float] = field(default_factory=list)

    def ious(self, qualifying: bool = True, kind: str | None = None) -> np.ndarray:
        """IoUs of the qualifying (or all visible moving) cars, optionally of one kind only."""
        return np.array([c.iou for k, c in self.cars
                         if (c.qualifies or not qualifying) and (kind is None or k == kind)], np.float64)

    def summary(self) -> dict[str, float]:
        """``qualifying``, ``all`` (car counts), ``mean_iou``, ``hit_rate`` (IoU >= 0.6) over the
        qualifying cars, ``mean_iou_all``, ``kept`` (mean static-kept fraction over frames) and
        ``kept_frames`` (share of frames with at least :data:`.evaluate.STATIC_TARGET`)."""
        q, a, k = self.ious(True), self.ious(False), np.array(self.kept)
        nan = float("nan")
        return {"qualifying": len(q), "all": len(a),
                "mean_iou": float(q.mean()) if q.size else nan,
                "hit_rate": float((q >= 0.6).mean()) if q.size else nan,
                "mean_iou_all": float(a.mean()) if a.size else nan,
                "kept": float(k.mean()) if k.size else nan,
                "kept_frames": float((k >= STATIC_TARGET).mean()) if k.size else nan}


def score_world(root: Path, sources: Mapping[str, FlowSource], modes: Mapping[str, Mapping[str, Any]],
                min_area: float | None = None, min_motion: float = MIN_MOTION_PX,
                drives: int | None = None) -> dict[tuple[str, str], Tally]:
    """Segment every frame of the world at ``root`` with every flow source and mode and score it.

    sources: name -> ``frame -> (H, W, 2)`` flow; modes: name -> ``segment_motion`` keyword
    arguments (must include ``mode``; ``K=True`` passes the frame's GT intrinsics). min_area: px at
    352 x 1216 (None = 3000), used by both the segmentation and the scoring.
    """
    out: dict[tuple[str, str], Tally] = {}
    for frame in synth_frames(root, drives):
        motion = independent_motion(frame.flow, frame.depth, frame.T, frame.K)
        for src, get_flow in sources.items():
            flow = get_flow(frame)
            for name, kw in modes.items():
                kw = dict(kw)
                if kw.pop("K", False):
                    kw["K"] = frame.K
                labels = segment_motion(flow, min_area=min_area, **kw)
                tally = out.setdefault((src, name), Tally())
                tally.cars += [(frame.kinds.get(c.oid, "?"), c) for c in
                               score_cars(labels, frame.obj, frame.moving, motion, frame.valid, min_area, min_motion)]
                tally.kept.append(static_kept(labels, frame.obj, frame.moving))
    return out
