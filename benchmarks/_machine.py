"""The machine line every benchmark table prints (CPU model from /proc/cpuinfo, core counts)."""

from __future__ import annotations

import os

from jdof_pipe.machine import cpu_model

__all__ = ["cores", "cpu_model"]


def cores() -> str:
    return f"{os.cpu_count()} cores ({len(os.sched_getaffinity(0))} usable)"
