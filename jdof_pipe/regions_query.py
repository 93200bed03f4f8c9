"""Query sample keys by region statistics from a ``segment`` entry's ``regions.parquet``.

A filter is comparisons joined by ``and`` / ``or`` (``and`` binds tighter), over per-sample columns:

============================  ===========================================================
``dynamic``                   number of dynamic regions (label > 0)
``regions``                   number of regions, the primary one included
``dynamic_area``              pixels in dynamic regions
``dynamic_fraction``          fraction of the image in dynamic regions
``max_dynamic_fraction``      the largest dynamic region's fraction of the image
============================  ===========================================================

e.g. ``"dynamic >= 2"`` or ``"dynamic >= 1 and max_dynamic_fraction > 0.02"``. Nothing is ``eval``'d.
"""

from __future__ import annotations

import operator
import re
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc

from jdof_pipe.errors import UserError
from jdof_pipe.parquetio import read_table

COLUMNS = ("dynamic", "regions", "dynamic_area", "dynamic_fraction", "max_dynamic_fraction")
_OPS = {">=": operator.ge, "<=": operator.le, "==": operator.eq, "!=": operator.ne, ">": operator.gt, "<": operator.lt}
_CMP = re.compile(r"^\s*([a-z_]+)\s*(>=|<=|==|!=|>|<)\s*(-?[0-9.]+(?:e-?[0-9]+)?)\s*$")


def per_sample(table: pa.Table) -> pa.Table:
    """Aggregate region rows to one row per sample key with the :data:`COLUMNS`."""
    dyn = pc.greater(table["region"], 0)
    t = table.append_column("is_dyn", pc.cast(dyn, pa.int64()))
    t = t.append_column("dyn_area", pc.multiply(t["is_dyn"], pc.cast(t["area"], pa.int64())))
    t = t.append_column("dyn_frac", pc.multiply(pc.cast(t["is_dyn"], pa.float64()), t["fraction"]))
    g = t.group_by("key").aggregate([("is_dyn", "sum"), ("region", "count"), ("dyn_area", "sum"),
                                     ("dyn_frac", "sum"), ("dyn_frac", "max")])
    return pa.table({"key": g["key"], "dynamic": g["is_dyn_sum"], "regions": g["region_count"],
                     "dynamic_area": g["dyn_area_sum"], "dynamic_fraction": g["dyn_frac_sum"],
                     "max_dynamic_fraction": g["dyn_frac_max"]}).sort_by("key")


def _mask(samples: pa.Table, clause: str) -> pa.ChunkedArray:
    m = _CMP.match(clause)
    if not m:
        raise UserError(f"bad filter clause {clause.strip()!r}: expected '<column> <op> <number>' "
                        f"with columns {', '.join(COLUMNS)} and ops {', '.join(_OPS)}")
    col, op, num = m.groups()
    if col not in COLUMNS:
        raise UserError(f"unknown filter column {col!r} (expected one of: {', '.join(COLUMNS)})")
    return _OPS[op](samples[col].to_numpy(), float(num))


def query_keys(regions_parquet: Path, expression: str) -> list[str]:
    """Sample keys (sorted) whose statistics satisfy ``expression``."""
    samples = per_sample(read_table(regions_parquet))
    if not expression.strip():
        return samples["key"].to_pylist()
    any_mask = None
    for disjunct in re.split(r"\bor\b", expression):
        all_mask = None
        for clause in re.split(r"\band\b", disjunct):
            m = _mask(samples, clause)
            all_mask = m if all_mask is None else all_mask & m
        any_mask = all_mask if any_mask is None else any_mask | all_mask
    return [k for k, keep in zip(samples["key"].to_pylist(), any_mask) if keep]
