"""Per-region statistics of a label map: the rows of ``regions.parquet``."""

from __future__ import annotations

import numpy as np


def region_stats(labels: np.ndarray, flow: np.ndarray) -> list[dict]:
    """One dict per region present in ``labels``, in label order.

    labels: ``(H, W)`` int >= 0 (e.g. from ``segment_motion``); flow: ``(H, W, 2)`` (u, v) in px.
    Keys: ``region`` (label), ``area`` (px), ``x0, y0, x1, y1`` (bounding box, half-open: the
    region lies within ``labels[y0:y1, x0:x1]``), ``mean_u``, ``mean_v`` (mean flow over the
    region, px), ``fraction`` (area / (H * W)).
    """
    if labels.ndim != 2 or flow.shape != (*labels.shape, 2):
        raise ValueError(f"region_stats: labels {labels.shape} and flow {flow.shape} "
                         "are not (H, W) and (H, W, 2)")
    lab = labels.astype(np.intp, copy=False)
    if lab.size == 0:
        return []
    if lab.min() < 0:
        raise ValueError("region_stats: labels must be >= 0")
    n = int(lab.max()) + 1
    flat = lab.ravel()
    area = np.bincount(flat, minlength=n)
    sum_u = np.bincount(flat, weights=flow[..., 0].ravel().astype(np.float64), minlength=n)
    sum_v = np.bincount(flat, weights=flow[..., 1].ravel().astype(np.float64), minlength=n)
    h, w = lab.shape
    in_row = np.zeros((n, h), bool)
    in_col = np.zeros((n, w), bool)
    in_row[lab, np.arange(h)[:, None]] = True
    in_col[lab, np.arange(w)[None, :]] = True
    rows = []
    for r in np.flatnonzero(area):
        ys, xs = np.flatnonzero(in_row[r]), np.flatnonzero(in_col[r])
        rows.append({"region": int(r), "area": int(area[r]), "x0": int(xs[0]), "y0": int(ys[0]),
                     "x1": int(xs[-1]) + 1, "y1": int(ys[-1]) + 1, "mean_u": float(sum_u[r] / area[r]),
                     "mean_v": float(sum_v[r] / area[r]), "fraction": float(area[r] / lab.size)})
    return rows
