"""The seven standard depth metrics (Eigen et al. 2014, as computed by monodepth2) and their mean.

For GT ``g`` and prediction ``p`` over N pixels, in float64:

* ``abs_rel  = mean(|g - p| / g)``
* ``sq_rel   = mean((g - p)^2 / g)``
* ``rmse     = sqrt(mean((g - p)^2))``
* ``rmse_log = sqrt(mean((log g - log p)^2))``
* ``a1, a2, a3 = mean(max(g / p, p / g) < 1.25 ** k)`` for k = 1, 2, 3 (strict ``<``).

The paper's tables call them AbsRel, SqRel, RMS, RMSlog, d1, d2, d3.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from jdof_pipe.metrics.checks import MetricInputError, as_float64, where

DEPTH_KEYS: tuple[str, ...] = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
HIGHER_IS_BETTER = ("a1", "a2", "a3")  # the delta < 1.25**k accuracies; every other depth metric is an error


def _positive(name: str, a: np.ndarray, sample: str | None) -> None:
    bad = ~(np.isfinite(a) & (a > 0))
    if bad.any():
        first = a[bad][0]
        raise MetricInputError(f"{name} must be finite and > 0 everywhere: {int(bad.sum())} of "
                               f"{a.size} values are not (e.g. {first!r}){where(sample)}")


def depth_errors(gt: ArrayLike, pred: ArrayLike, *, sample: str | None = None) -> dict[str, float]:
    """The seven depth metrics of matched GT and predicted depths.

    gt, pred: ``(N,)`` depths in metres (any equal shapes are accepted and flattened), already
    masked, scaled and clamped by the caller (see :mod:`jdof_pipe.metrics.protocols`).
    Returns ``{abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3}`` as Python floats.
    Raises :class:`MetricInputError` (a ``UserError`` and ``ValueError``) when the shapes differ,
    the arrays are empty, or a value is not finite and positive.
    """
    g = as_float64("gt", gt, sample)
    p = as_float64("pred", pred, sample)
    if g.shape != p.shape:
        raise MetricInputError(f"gt has shape {g.shape} but pred has shape {p.shape}{where(sample)}")
    if g.size == 0:
        raise MetricInputError(f"no pixels to evaluate: gt and pred are empty{where(sample)}")
    g, p = g.ravel(), p.ravel()
    _positive("gt", g, sample)
    _positive("pred", p, sample)

    thresh = np.maximum(g / p, p / g)
    diff = g - p
    log_diff = np.log(g) - np.log(p)
    return {
        "abs_rel": float(np.mean(np.abs(diff) / g)),
        "sq_rel": float(np.mean(diff ** 2 / g)),
        "rmse": float(np.sqrt(np.mean(diff ** 2))),
        "rmse_log": float(np.sqrt(np.mean(log_diff ** 2))),
        "a1": float(np.mean(thresh < 1.25)),
        "a2": float(np.mean(thresh < 1.25 ** 2)),
        "a3": float(np.mean(thresh < 1.25 ** 3)),
    }


def mean_errors(per_image: Sequence[Mapping[str, float]]) -> dict[str, float]:
    """The mean of each metric over images (the Eigen protocol's "per image, then averaged").

    per_image: one dict per image, all with the same keys (e.g. :func:`depth_errors` results).
    Summed with ``math.fsum``, so the result does not depend on the order of the images.
    """
    if len(per_image) == 0:
        raise MetricInputError("no images to average: the list of per-image errors is empty")
    keys = list(per_image[0].keys())
    for i, errs in enumerate(per_image):
        if set(errs.keys()) != set(keys):
            raise MetricInputError(f"per-image errors #{i} has keys {sorted(errs)}, "
                                   f"expected {sorted(keys)}")
    n = len(per_image)
    return {k: math.fsum(float(errs[k]) for errs in per_image) / n for k in keys}
