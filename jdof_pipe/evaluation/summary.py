"""Dataset figures from per-frame rows: depth means (all / static / dynamic) and pooled flow errors."""

from __future__ import annotations

import statistics
from typing import Any, Mapping, Sequence

from jdof_pipe.metrics import DEPTH_KEYS, HIGHER_IS_BETTER, mean_errors, pool_flow_errors

Row = Mapping[str, Any]


def _means(rows: Sequence[Row], prefix: str) -> tuple[dict[str, float] | None, int]:
    sel = [r for r in rows if r[f"{prefix}abs_rel"] is not None]
    if not sel:
        return None, 0
    return mean_errors([{k: r[f"{prefix}{k}"] for k in DEPTH_KEYS} for r in sel]), len(sel)


def depth_summary(rows: Sequence[Row]) -> dict[str, dict[str, Any]]:
    """``{model: {frames, all, static, dynamic, frames_static, frames_dynamic, ratio_median, ratio_std}}``.

    Each figure is the mean over frames of the per-frame metric (the Eigen "per image, then
    averaged"); static / dynamic average over the frames that have such valid pixels (None if none).
    """
    out: dict[str, dict[str, Any]] = {}
    for model in sorted({r["model"] for r in rows}):
        sel = [r for r in rows if r["model"] == model]
        all_, n = _means(sel, "")
        static, n_static = _means(sel, "static_")
        dynamic, n_dynamic = _means(sel, "dynamic_")
        ratios = [float(r["ratio"]) for r in sel]
        out[model] = {"frames": n, "all": all_, "static": static, "dynamic": dynamic,
                      "frames_static": n_static, "frames_dynamic": n_dynamic,
                      "ratio_median": statistics.median(ratios),
                      "ratio_std": statistics.pstdev(ratios) / statistics.mean(ratios)}
    return out


def beats(summary: Mapping[str, Mapping[str, Any]], better: str, worse: str) -> dict[str, bool]:
    """Per depth metric: is model ``better``'s mean better than ``worse``'s (lower errors, higher a_k)?"""
    a, b = summary[better]["all"], summary[worse]["all"]
    return {k: (a[k] > b[k]) if k in HIGHER_IS_BETTER else (a[k] < b[k]) for k in DEPTH_KEYS}


DEPTH_REFERENCES = ("untrained", "constant", "monodepth2")  # the rows the trained net is compared with


def comparisons(summary: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, bool]]:
    """``{"trained_beats_<ref>": beats(trained, ref)}`` for each of :data:`DEPTH_REFERENCES` present."""
    return {f"trained_beats_{ref}": beats(summary, "trained", ref) for ref in DEPTH_REFERENCES if ref in summary}


FLOW_COUNTS = ("n_valid", "n_outliers", "epe_sum", "epe", "fl_all")
FLOW_OBJ = ("n_valid_bg", "n_outliers_bg", "n_valid_fg", "n_outliers_fg", "fl_bg", "fl_fg")


def flow_summary(rows: Sequence[Row]) -> dict[str, dict[str, Any]]:
    """``{model: {mask: pooled}}`` with ``mask`` in occ / noc and ``pooled`` from
    :func:`~jdof_pipe.metrics.pool_flow_errors` (Fl pooled over pixels, EPE the mean per image)."""
    out: dict[str, dict[str, Any]] = {}
    for model in sorted({r["model"] for r in rows}):
        out[model] = {}
        for mask in ("occ", "noc"):
            sel = [r for r in rows if r["model"] == model and r["mask"] == mask]
            if not sel:
                continue
            per = [{k: r[k] for k in FLOW_COUNTS + FLOW_OBJ if r.get(k) is not None or k in FLOW_COUNTS}
                   for r in sel]
            if any("n_valid_fg" not in p for p in per):
                per = [{k: p[k] for k in FLOW_COUNTS} for p in per]
            out[model][mask] = pool_flow_errors(per)
    return out
