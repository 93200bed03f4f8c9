"""The study's table: one row per variant (mean over seeds), the baselines and the paper's rows.

Columns (``COLUMNS``): the paper's seven depth metrics, AbsRel on static and on dynamic pixels,
flow EPE and Fl-all (%). A cell is None where the figure does not exist (no dynamic pixels; the
paper's ablation reports depth only).
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from jdof_pipe.ablation.paper import PAPER_ABLATION, row_label
from jdof_pipe.metrics import DEPTH_KEYS

COLUMNS: tuple[tuple[str, str], ...] = (
    ("abs_rel", "AbsRel"), ("sq_rel", "SqRel"), ("rmse", "RMS"), ("rmse_log", "RMSlog"),
    ("a1", "d1"), ("a2", "d2"), ("a3", "d3"), ("abs_rel_static", "AbsRel static"),
    ("abs_rel_dynamic", "AbsRel dynamic"), ("epe", "EPE"), ("fl_all", "Fl-all %"))
Key = tuple[str, bool, "int | None"]  # (kind, bilateral, min_area)


@dataclass(frozen=True)
class TableRow:
    """``group``: ``ours`` (a variant), ``baseline`` (untrained / DIS) or ``paper`` (KITTI reference)."""

    label: str
    group: str
    values: dict[str, float | None]
    key: Key | None = None
    abs_rel_std: float | None = None  # seed-to-seed spread (population std), with >1 seed
    seeds: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


def flatten(depth: Mapping[str, Any] | None, flow: Mapping[str, Any] | None) -> dict[str, float | None]:
    """One run's (or baseline's) figures as ``{column: value}``."""
    d = (depth or {}).get("all") or {}
    static, dynamic = (depth or {}).get("static"), (depth or {}).get("dynamic")
    out: dict[str, float | None] = {k: d.get(k) for k in DEPTH_KEYS}
    out["abs_rel_static"] = static["abs_rel"] if static else None
    out["abs_rel_dynamic"] = dynamic["abs_rel"] if dynamic else None
    out["epe"] = (flow or {}).get("epe")
    out["fl_all"] = (flow or {}).get("fl_all")
    return out


def _mean(values: Sequence[float | None]) -> float | None:
    return None if not values or any(v is None for v in values) else statistics.fmean(values)  # type: ignore[arg-type]


def variant_row(variant: Mapping[str, Any]) -> TableRow:
    """A variant's row from its record in ablation.json: every column averaged over its runs."""
    runs = [flatten(r["depth"], r["flow"]) for r in variant["runs"]]
    values = {k: _mean([r[k] for r in runs]) for k, _ in COLUMNS}
    rels = [r["abs_rel"] for r in runs if r["abs_rel"] is not None]
    std = statistics.pstdev(rels) if len(rels) > 1 else None
    key: Key = (variant["kind"], bool(variant["bilateral"]), variant["min_area"])
    extra = {"min_area_px": variant.get("min_area_px"), "id": variant["id"],
             "train_seconds": sum(r["train_seconds"] for r in variant["runs"]),
             "wall_seconds": sum(r["wall_seconds"] for r in variant["runs"]),
             "steps": sum(r["steps"] for r in variant["runs"])}
    return TableRow(variant["label"], "ours", values, key, std, len(runs), extra)


BASELINE_LABELS = {"untrained": "untrained network (same init)", "constant": "constant depth (median-scaled)",
                   "dis": "OpenCV DIS (flow only)"}


def table_rows(results: Mapping[str, Any], paper: bool = True) -> list[TableRow]:
    """Variants in the study's order, then the baselines, then (``paper``) the paper's rows."""
    rows = [variant_row(v) for v in results["variants"] if v["runs"]]
    baselines = results.get("baselines", {})
    for name in [n for n in BASELINE_LABELS if n in baselines] + sorted(set(baselines) - set(BASELINE_LABELS)):
        b = baselines[name]  # a fixed order: ablation.json is written with sorted keys
        rows.append(TableRow(BASELINE_LABELS.get(name, name), "baseline", flatten(b.get("depth"), b.get("flow"))))
    if paper:
        for kind, bie, t_r, metrics in PAPER_ABLATION:
            values = {k: metrics.get(k) for k, _ in COLUMNS}
            rows.append(TableRow(f"{row_label(kind, bie, None)} (paper, KITTI)", "paper", values, (kind, bie, t_r)))
    return rows


def abs_rel_by_key(rows: Sequence[TableRow], group: str) -> dict[Key, float]:
    """``{(kind, bilateral, min_area): AbsRel}`` of one group's rows (rows without AbsRel left out)."""
    return {r.key: r.values["abs_rel"] for r in rows  # type: ignore[misc]
            if r.group == group and r.key is not None and r.values.get("abs_rel") is not None}


def spread_by_key(rows: Sequence[TableRow]) -> dict[Key, float]:
    return {r.key: r.abs_rel_std for r in rows if r.group == "ours" and r.key is not None and r.abs_rel_std is not None}
