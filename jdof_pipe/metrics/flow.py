"""KITTI optical-flow metrics: end-point error and the Fl outlier rates (all / bg / fg).

A valid pixel is an outlier when its end-point error is > 3 px **and** > 5 % of the GT flow's
magnitude (KITTI 2015 devkit: ``f_dist > 3 && f_dist / f_mag > 0.05``; a zero GT flow with an
error over 3 px is therefore an outlier). Written here as ``epe > 0.05 * |gt|``, which is the same
test without the division.

Aggregating over images (:func:`pool_flow_errors`):

* ``fl_all``, ``fl_bg``, ``fl_fg`` pool outliers over all valid pixels of all images, as the
  KITTI 2015 devkit does (it sums per-image outlier and pixel counts, then divides). This is
  *not* the mean of the per-image rates.
* ``epe`` is the mean of the per-image EPEs, as the KITTI 2012 flow devkit does for its
  average-error statistics (``flowErrorsAverage`` per image, then ``statMean`` over images) and
  as RAFT's KITTI evaluation does; the 2015 devkit reports no EPE at all.
  ``epe_pixel`` is the alternative: the EPE pooled over all valid pixels of all images.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from jdof_pipe.metrics.checks import MetricInputError, as_float64, as_mask, where

ABS_THRESH_PX = 3.0
REL_THRESH = 0.05


def end_point_error(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """``|pred - gt|_2`` per pixel: ``(H, W, 2)`` x2 -> ``(H, W)`` float64."""
    d = np.asarray(pred, dtype=np.float64) - np.asarray(gt, dtype=np.float64)
    return np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)


def is_outlier(epe: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """KITTI outliers: epe ``(H, W)`` and gt ``(H, W, 2)`` -> ``(H, W)`` bool."""
    g = np.asarray(gt, dtype=np.float64)
    mag = np.sqrt(g[..., 0] ** 2 + g[..., 1] ** 2)
    return (epe > ABS_THRESH_PX) & (epe > REL_THRESH * mag)


def _rate(n_out: int, n: int) -> float | None:
    return 100.0 * n_out / n if n > 0 else None


FlowResult = dict[str, float | int | None]


def flow_errors(pred: ArrayLike, gt: ArrayLike, valid: ArrayLike,
                obj_map: ArrayLike | None = None, *, sample: str | None = None) -> FlowResult:
    """EPE and Fl-all of one image.

    pred, gt: ``(H, W, 2)`` flow in pixels (u, v); valid: ``(H, W)`` bool GT mask;
    obj_map: optional ``(H, W)`` KITTI object map (``> 0`` = foreground, i.e. moving objects).
    Returns ``{"epe", "fl_all" (percent), "n_valid", "n_outliers", "epe_sum"}`` and, with an
    obj_map, ``fl_bg``, ``fl_fg`` (percent, ``None`` when the class has no valid pixel) and
    ``n_valid_bg``, ``n_outliers_bg``, ``n_valid_fg``, ``n_outliers_fg``. The counts and
    ``epe_sum`` are what :func:`pool_flow_errors` pools.
    """
    p = as_float64("pred flow", pred, sample)
    g = as_float64("gt flow", gt, sample)
    if g.ndim != 3 or g.shape[2] != 2:
        raise MetricInputError(f"gt flow must be (H, W, 2), got shape {g.shape}{where(sample)}")
    if p.shape != g.shape:
        raise MetricInputError(f"pred flow has shape {p.shape} but gt flow {g.shape}{where(sample)}")
    v = as_mask("valid", valid, g.shape[:2], sample)
    if not v.any():
        raise MetricInputError(f"the GT flow has no valid pixel{where(sample)}")
    if not (np.isfinite(p[v]).all() and np.isfinite(g[v]).all()):
        raise MetricInputError(f"flow has non-finite values at valid pixels{where(sample)}")

    epe = end_point_error(p[v], g[v])
    out = is_outlier(epe, g[v])
    n_valid, n_out = int(v.sum()), int(out.sum())
    epe_sum = math.fsum(epe.tolist())
    res: FlowResult = {
        "epe": epe_sum / n_valid, "fl_all": 100.0 * n_out / n_valid,
        "n_valid": n_valid, "n_outliers": n_out, "epe_sum": epe_sum}
    if obj_map is not None:
        obj = np.asarray(obj_map)
        if obj.shape != g.shape[:2]:
            raise MetricInputError(f"obj_map has shape {obj.shape}, expected {g.shape[:2]}"
                                   f"{where(sample)}")
        fg = obj[v] > 0
        for name, sel in (("bg", ~fg), ("fg", fg)):
            n, k = int(sel.sum()), int(out[sel].sum())
            res[f"n_valid_{name}"], res[f"n_outliers_{name}"] = n, k
            res[f"fl_{name}"] = _rate(k, n)
    return res


def pool_flow_errors(per_image: Sequence[Mapping[str, float | int | None]]) -> FlowResult:
    """Dataset figures from :func:`flow_errors` results (see the module docstring for the rules).

    Returns ``{"epe", "epe_pixel", "fl_all", "n_images", "n_valid", "n_outliers"}`` and, when
    every image was evaluated with an obj_map, ``fl_bg`` / ``fl_fg`` with their counts.
    """
    if len(per_image) == 0:
        raise MetricInputError("no images to pool: the list of per-image flow errors is empty")
    n_valid = sum(int(r["n_valid"]) for r in per_image)
    n_out = sum(int(r["n_outliers"]) for r in per_image)
    res: FlowResult = {
        "epe": math.fsum(float(r["epe"]) for r in per_image) / len(per_image),
        "epe_pixel": math.fsum(float(r["epe_sum"]) for r in per_image) / n_valid,
        "fl_all": 100.0 * n_out / n_valid,
        "n_images": len(per_image), "n_valid": n_valid, "n_outliers": n_out}
    with_obj = ["n_valid_fg" in r for r in per_image]
    if any(with_obj) and not all(with_obj):
        raise MetricInputError("some images were evaluated with an obj_map and some without: "
                               "cannot pool fl_bg / fl_fg")
    if all(with_obj):
        for name in ("bg", "fg"):
            n = sum(int(r[f"n_valid_{name}"]) for r in per_image)
            k = sum(int(r[f"n_outliers_{name}"]) for r in per_image)
            res[f"n_valid_{name}"], res[f"n_outliers_{name}"] = n, k
            res[f"fl_{name}"] = _rate(k, n)
    return res
