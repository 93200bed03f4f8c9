"""How ``plan --estimate`` prints a stage's projected cost (one line, and a JSON row)."""

from __future__ import annotations

from typing import Any

from jdof_pipe.scheduler.estimate import Estimate


def _duration(seconds: float) -> str:
    if seconds < 10:
        return f"{seconds:.1f} s"
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def estimate_text(e: Estimate) -> str:
    if e.measure is None:
        return "estimate: no timings recorded for this stage yet (run it once, e.g. on a small manifest)"
    m = e.measure
    per = f"{_duration(m.wall)} per {m.unit} (from {m.source}, {m.count} {m.unit}s)"
    if e.units is None or e.cpu_hours is None or e.wall_seconds is None:
        return f"estimate: {per}; size of the full run not known yet (its inputs are not built)"
    return (f"estimate: {e.units} {m.unit}s x {per}: {e.cpu_hours:.2f} CPU-hours, wall "
            f"{_duration(e.wall_seconds)} (one task {_duration(e.per_task_seconds or 0.0)})")


def estimate_row(e: Estimate) -> dict[str, Any]:
    m = e.measure
    return {"source": m.source if m else None, "unit": m.unit if m else None,
            "measured_units": m.count if m else None, "wall_per_unit": m.wall if m else None,
            "cpu_per_unit": m.cpu if m else None, "units": e.units, "cpu_hours": e.cpu_hours,
            "wall_seconds": e.wall_seconds, "per_task_seconds": e.per_task_seconds}
