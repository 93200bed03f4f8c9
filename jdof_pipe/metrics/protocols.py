"""Depth evaluation protocols on one frame: Eigen (velodyne GT) and benchmark (annotated GT).

Both follow monodepth2's ``evaluate_depth.py``, in this order:

1. The prediction is resized to the GT size with ``cv2.resize`` (bilinear). With
   ``pred_is="disparity"`` (the default, as in monodepth2) the *disparity* is resized and then
   inverted; with ``pred_is="depth"`` the depth is resized directly. The two differ wherever the
   prediction is not constant (bilinear interpolation does not commute with 1/x). Pass the
   disparity after monodepth2's ``disp_to_depth`` scaling, not the raw sigmoid. The resize runs
   in the prediction's own float type (float32 for a float32 map, as in monodepth2), everything
   after it in float64. A prediction already at the GT size is used as it is.
2. ``depth *= scale_factor`` (monodepth2's ``pred_depth_scale_factor``, 1 for mono training).
3. Valid pixels. Eigen: ``min_depth < gt < max_depth`` and inside the Garg crop. Benchmark
   (the improved, annotated KITTI depth GT): ``gt > 0``, no crop, no upper bound on the GT.
4. Per-image median scaling over the valid pixels: ``ratio = median(gt) / median(pred)``,
   ``pred *= ratio``.
5. Clamp the prediction to ``[min_depth, max_depth]``.
6. :func:`~jdof_pipe.metrics.depth.depth_errors` over the valid pixels; the dataset figure is
   :func:`~jdof_pipe.metrics.depth.mean_errors` of the per-image results.

``max_depth`` is an option: the convention (and DESIGN §4) is 80 m; the paper's text mentions
depths bounded to 0-120 m, which is ``max_depth=120``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from numpy.typing import ArrayLike

from jdof_pipe.metrics.checks import MetricInputError, as_float64, where
from jdof_pipe.metrics.depth import depth_errors

PredKind = Literal["disparity", "depth"]

#: Garg et al.'s crop as fractions of (rows from, rows to, cols from, cols to).
GARG_CROP: tuple[float, float, float, float] = (0.40810811, 0.99189189, 0.03594771, 0.96405229)


def garg_crop_mask(height: int, width: int) -> np.ndarray:
    """Boolean ``(H, W)`` mask of the Garg crop, indices truncated to int32 as monodepth2 does."""
    top, bottom, left, right = np.array([GARG_CROP[0] * height, GARG_CROP[1] * height,
                                         GARG_CROP[2] * width, GARG_CROP[3] * width]).astype(np.int32)
    mask = np.zeros((height, width), dtype=bool)
    mask[top:bottom, left:right] = True
    return mask


def prediction_at_gt_size(pred: ArrayLike, size: tuple[int, int], pred_is: PredKind = "disparity",
                          *, sample: str | None = None) -> np.ndarray:
    """Predicted depth ``(H, W)`` float64 at GT ``size = (H, W)`` from a ``(h, w)`` disparity or depth.

    pred: ``(h, w)`` or ``(1, h, w)``; it must be finite and > 0 everywhere.
    """
    if pred_is not in ("disparity", "depth"):
        raise MetricInputError(f"pred_is must be 'disparity' or 'depth', got {pred_is!r}")
    arr = np.asarray(pred)
    if arr.ndim == 3 and arr.shape[0] == 1:
        arr = arr[0]
    if arr.ndim != 2 or arr.size == 0:
        raise MetricInputError(f"prediction must be a non-empty (h, w) map, got shape {arr.shape}"
                               f"{where(sample)}")
    if arr.dtype not in (np.float32, np.float64):
        arr = as_float64("prediction", arr, sample)
    if not (np.isfinite(arr) & (arr > 0)).all():
        raise MetricInputError(f"predicted {pred_is} must be finite and > 0 everywhere{where(sample)}")
    if arr.shape != tuple(size):
        arr = cv2.resize(arr, (int(size[1]), int(size[0])), interpolation=cv2.INTER_LINEAR)
    arr = arr.astype(np.float64)
    return 1.0 / arr if pred_is == "disparity" else arr


@dataclass(frozen=True)
class PreparedFrame:
    """One frame after steps 1-5: ``gt`` and ``pred`` ``(H, W)`` float64, ``valid`` ``(H, W)`` bool."""

    gt: np.ndarray
    pred: np.ndarray
    valid: np.ndarray
    ratio: float


def prepare_frame(gt_depth: ArrayLike, pred: ArrayLike, *, pred_is: PredKind = "disparity",
                  min_depth: float = 1e-3, max_depth: float = 80.0, garg_crop: bool = True,
                  bound_gt: bool = True, median_scaling: bool = True, scale_factor: float = 1.0,
                  sample: str | None = None) -> PreparedFrame:
    """Steps 1-5 of the module docstring on GT ``(H, W)`` (0 = no measurement) and a prediction.

    bound_gt: valid GT is ``min_depth < gt < max_depth`` (Eigen) rather than ``gt > 0`` (benchmark).
    Raises :class:`MetricInputError` for a bad GT map, bad options, or a frame with no valid pixel.
    """
    if not 0 <= min_depth < max_depth:
        raise MetricInputError(f"need 0 <= min_depth < max_depth, got {min_depth}, {max_depth}")
    if not (np.isfinite(scale_factor) and scale_factor > 0):
        raise MetricInputError(f"scale_factor must be finite and > 0, got {scale_factor}")
    gt = as_float64("gt_depth", gt_depth, sample)
    if gt.ndim != 2 or gt.size == 0:
        raise MetricInputError(f"gt_depth must be a non-empty (H, W) map, got shape {gt.shape}"
                               f"{where(sample)}")
    if not (np.isfinite(gt) & (gt >= 0)).all():
        raise MetricInputError(f"gt_depth must be finite and >= 0 (0 = no measurement){where(sample)}")
    depth = prediction_at_gt_size(pred, gt.shape, pred_is, sample=sample) * scale_factor

    valid = (gt > min_depth) & (gt < max_depth) if bound_gt else gt > 0
    if garg_crop:
        valid &= garg_crop_mask(*gt.shape)
    if not valid.any():
        raise MetricInputError(f"no valid GT pixel in the evaluated region{where(sample)}")
    ratio = float(np.median(gt[valid]) / np.median(depth[valid])) if median_scaling else 1.0
    depth = np.clip(depth * ratio, min_depth, max_depth)
    return PreparedFrame(gt=gt, pred=depth, valid=valid, ratio=ratio)


def eigen_frame_errors(gt_depth: ArrayLike, pred: ArrayLike, *, pred_is: PredKind = "disparity",
                       min_depth: float = 1e-3, max_depth: float = 80.0, garg_crop: bool = True,
                       median_scaling: bool = True, scale_factor: float = 1.0,
                       sample: str | None = None) -> tuple[dict[str, float], float]:
    """Eigen protocol on one frame: velodyne GT ``(H, W)``, prediction ``(h, w)`` -> (errors, ratio).

    ``ratio`` is the median-scaling factor (1.0 when ``median_scaling`` is off).
    """
    frame = prepare_frame(gt_depth, pred, pred_is=pred_is, min_depth=min_depth,
                          max_depth=max_depth, garg_crop=garg_crop, bound_gt=True,
                          median_scaling=median_scaling, scale_factor=scale_factor, sample=sample)
    return depth_errors(frame.gt[frame.valid], frame.pred[frame.valid], sample=sample), frame.ratio


def benchmark_frame_errors(gt_depth: ArrayLike, pred: ArrayLike, *, pred_is: PredKind = "disparity",
                           min_depth: float = 1e-3, max_depth: float = 80.0,
                           garg_crop: bool = False, median_scaling: bool = True,
                           scale_factor: float = 1.0,
                           sample: str | None = None) -> tuple[dict[str, float], float]:
    """Benchmark protocol (annotated GT, ``gt > 0``, no crop by default) -> (errors, ratio)."""
    frame = prepare_frame(gt_depth, pred, pred_is=pred_is, min_depth=min_depth,
                          max_depth=max_depth, garg_crop=garg_crop, bound_gt=False,
                          median_scaling=median_scaling, scale_factor=scale_factor, sample=sample)
    return depth_errors(frame.gt[frame.valid], frame.pred[frame.valid], sample=sample), frame.ratio


def _dynamic_at_gt_size(dynamic: ArrayLike, size: tuple[int, int], sample: str | None) -> np.ndarray:
    arr = np.asarray(dynamic)
    if arr.dtype != bool and not np.issubdtype(arr.dtype, np.integer):
        raise MetricInputError(f"dynamic mask must be bool or integer labels, got dtype {arr.dtype}"
                               f"{where(sample)}")
    if arr.ndim != 2 or arr.size == 0:
        raise MetricInputError(f"dynamic mask must be a non-empty (h, w) map, got shape {arr.shape}"
                               f"{where(sample)}")
    mask = (arr > 0).astype(np.uint8)
    if mask.shape != tuple(size):
        mask = cv2.resize(mask, (int(size[1]), int(size[0])), interpolation=cv2.INTER_NEAREST)
    return mask.astype(bool)


def split_static_dynamic(gt_depth: ArrayLike, pred: ArrayLike, dynamic: ArrayLike, *,
                         pred_is: PredKind = "disparity", min_depth: float = 1e-3,
                         max_depth: float = 80.0, garg_crop: bool = True, bound_gt: bool = True,
                         median_scaling: bool = True, scale_factor: float = 1.0,
                         sample: str | None = None) -> dict[str, object]:
    """Depth errors of one frame over all, static and dynamic valid pixels.

    gt_depth ``(H, W)``; pred ``(h, w)`` as in :func:`prepare_frame` (Eigen options by default;
    ``garg_crop=False, bound_gt=False`` gives the benchmark protocol); dynamic: ``(H, W)`` or
    ``(h, w)`` bool mask, or integer region labels where ``> 0`` is dynamic (segmentation labels,
    0 = primary/static); another size than the GT's is resized nearest-neighbour.
    One median-scaling ratio per frame, over all valid pixels, so that the three sets of errors
    are of the same scaled prediction.
    Returns ``{"all": errors, "static": errors | None, "dynamic": errors | None,
    "n_static": int, "n_dynamic": int, "ratio": float}``; a part with no valid pixel is ``None``.
    """
    frame = prepare_frame(gt_depth, pred, pred_is=pred_is, min_depth=min_depth,
                          max_depth=max_depth, garg_crop=garg_crop, bound_gt=bound_gt,
                          median_scaling=median_scaling, scale_factor=scale_factor, sample=sample)
    dyn = _dynamic_at_gt_size(dynamic, frame.gt.shape, sample)
    parts: dict[str, np.ndarray] = {"static": frame.valid & ~dyn, "dynamic": frame.valid & dyn}
    out: dict[str, object] = {
        "all": depth_errors(frame.gt[frame.valid], frame.pred[frame.valid], sample=sample)}
    for name, sel in parts.items():
        out[name] = depth_errors(frame.gt[sel], frame.pred[sel], sample=sample) if sel.any() else None
        out[f"n_{name}"] = int(sel.sum())
    out["ratio"] = frame.ratio
    return out
