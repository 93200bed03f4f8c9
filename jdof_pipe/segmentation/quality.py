"""Mask quality against exact ground truth (DESIGN §4): recall and precision of the dynamic regions.

Per frame, every moving object falls in a bucket by its *own motion* (px: the GT flow minus the
flow it would have if static; :mod:`.sample_gt` gives one value per object), and two pixel
counts are kept per bucket: the object's pixels and those of them inside a dynamic region
(label 1..254; :data:`~jdof_pipe.segmentation.regions.IGNORE`, in no region, is not dynamic). With ``dynamic`` = all pixels of dynamic regions:

* recall = moving-object pixels inside dynamic regions / all moving-object pixels;
* precision = dynamic-region pixels on moving objects / all dynamic-region pixels.

The headline pair counts the *visibly moving* objects (own motion >= :data:`VISIBLE_PX`); the
``_all`` pair every moving object; per bucket, recall is that bucket's, and ``precision_share`` the
share of all dynamic pixels that lie on objects of that bucket (summed over the buckets, the
``_all`` precision). Counts are plain integers so that parts add up (:func:`add_counts`) and the
finalize step derives the ratios once (:func:`quality_summary`); a ratio over no pixels is None.

A training with ``max_regions: k`` uses only each sample's ``k`` largest dynamic regions (labels
1..k). So the counts also keep, per region rank (1..:data:`RANKS`, larger ranks pooled in the last),
the dynamic pixels and the visibly moving pixels in them, and the summary's ``capped`` gives the
headline pair for the masks such a training uses (:func:`capped_quality`).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from jdof_pipe.segmentation.regions import IGNORE

VISIBLE_PX = 4.0
RANKS = 8
BUCKETS: tuple[tuple[str, float, float], ...] = (
    ("<2 px", 0.0, 2.0), ("2-4 px", 2.0, 4.0), ("4-10 px", 4.0, 10.0), (">=10 px", 10.0, math.inf))
Counts = dict[str, Any]


def empty_counts() -> Counts:
    """Counts of no frame: ``frames``, ``dynamic_px`` and per bucket ``objects``, ``pixels``, ``in_dynamic``."""
    return {"frames": 0, "dynamic_px": 0,
            "buckets": {name: {"objects": 0, "pixels": 0, "in_dynamic": 0} for name, _, _ in BUCKETS},
            "ranks": {"dynamic_px": [0] * RANKS, "visible_in_dynamic": [0] * RANKS}}


def bucket_of(motion: float) -> str:
    """The bucket name of an object's own motion (px)."""
    return next(name for name, _, hi in BUCKETS if motion < hi)


def frame_counts(labels: np.ndarray, obj: np.ndarray, motion: Mapping[int, float]) -> Counts:
    """One frame's counts. labels ``(H, W)`` int (0 = primary, 1..254 dynamic, 255 no region); obj ``(H, W)`` int object
    ids (0 = static world) at the same size; motion: own motion (px) of each *moving* object id
    (ids not in it, e.g. parked cars, count as static). Objects with no pixel here are skipped."""
    if labels.shape != obj.shape:
        raise ValueError(f"frame_counts: labels {labels.shape} and object ids {obj.shape} differ in size")
    ids = obj.astype(np.int64).ravel()
    flat = labels.ravel()
    dynamic = (flat > 0) & (flat != IGNORE)
    n = int(ids.max(initial=0)) + 1
    pixels = np.bincount(ids, minlength=n)
    inside = np.bincount(ids[dynamic], minlength=n)
    out = empty_counts()
    out["frames"], out["dynamic_px"] = 1, int(dynamic.sum())
    rank = np.minimum(flat[dynamic].astype(np.int64), RANKS) - 1
    visible = np.zeros(n, bool)
    visible[[o for o, m in motion.items() if 0 < o < n and m >= VISIBLE_PX]] = True
    out["ranks"] = {"dynamic_px": np.bincount(rank, minlength=RANKS).tolist(),
                    "visible_in_dynamic": np.bincount(rank[visible[ids[dynamic]]], minlength=RANKS).tolist()}
    for oid, m in motion.items():
        if 0 < oid < n and pixels[oid]:
            b = out["buckets"][bucket_of(float(m))]
            b["objects"] += 1
            b["pixels"] += int(pixels[oid])
            b["in_dynamic"] += int(inside[oid])
    return out


def add_counts(a: Counts, b: Counts) -> Counts:
    """The counts of both (e.g. two frames, two parts)."""
    out = empty_counts()
    out["frames"] = a["frames"] + b["frames"]
    out["dynamic_px"] = a["dynamic_px"] + b["dynamic_px"]
    for name, _, _ in BUCKETS:
        for k in ("objects", "pixels", "in_dynamic"):
            out["buckets"][name][k] = a["buckets"][name][k] + b["buckets"][name][k]
    for k in ("dynamic_px", "visible_in_dynamic"):
        out["ranks"][k] = [x + y for x, y in zip(a["ranks"][k], b["ranks"][k])]
    return out


def _ratio(num: int, den: int) -> float | None:
    return num / den if den else None


def parts_summary(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """The summary's ``quality`` (and ``quality_reason`` when there is none) from the per-part records
    the segment stage writes: ``{"counts", "samples_without_gt"}``, or ``{"reason"}`` without GT."""
    missing = [q["reason"] for q in parts if "counts" not in q]
    if missing or not parts:
        return {"quality": None, "quality_reason": missing[0] if missing else "no parts"}
    counts = empty_counts()
    for q in parts:
        counts = add_counts(counts, q["counts"])
    return {"quality": {**quality_summary(counts), "samples_without_gt": sum(q["samples_without_gt"] for q in parts)}}


def quality_summary(counts: Counts) -> dict[str, Any]:
    """Recall and precision (visibly moving objects and all moving ones), per bucket recall and
    precision share, and the pixel counts they come from (module docstring)."""
    buckets = counts["buckets"]
    visible = [name for name, lo, _ in BUCKETS if lo >= VISIBLE_PX]
    moving = sum(buckets[b]["pixels"] for b in visible)
    hit = sum(buckets[b]["in_dynamic"] for b in visible)
    moving_all = sum(b["pixels"] for b in buckets.values())
    hit_all = sum(b["in_dynamic"] for b in buckets.values())
    dyn = counts["dynamic_px"]
    return {
        "visible_motion_px": VISIBLE_PX, "frames": counts["frames"],
        "recall": _ratio(hit, moving), "precision": _ratio(hit, dyn),
        "recall_all": _ratio(hit_all, moving_all), "precision_all": _ratio(hit_all, dyn),
        "pixels": {"moving": moving, "moving_in_dynamic": hit, "moving_all": moving_all,
                   "moving_all_in_dynamic": hit_all, "dynamic": dyn},
        "buckets": {name: {**b, "recall": _ratio(b["in_dynamic"], b["pixels"]),
                           "precision_share": _ratio(b["in_dynamic"], dyn)} for name, b in buckets.items()},
        "ranks": counts["ranks"],
        "capped": {str(k): capped_quality(counts, k, moving) for k in range(1, RANKS)},
    }


def capped_quality(counts: Counts, k: int, moving: int) -> dict[str, float | None]:
    """Recall and precision of the visibly moving objects (``moving`` of their pixels in all) when
    only each sample's ``k`` largest dynamic regions count (``k < RANKS``)."""
    hit = sum(counts["ranks"]["visible_in_dynamic"][:k])
    return {"recall": _ratio(hit, moving), "precision": _ratio(hit, sum(counts["ranks"]["dynamic_px"][:k]))}
