"""The machine a run or benchmark was measured on (CPU model from /proc/cpuinfo, cores, torch threads)."""

from __future__ import annotations

import os
import platform
import socket
from pathlib import Path
from typing import Any


def cpu_model() -> str:
    """The CPU model name (/proc/cpuinfo), else what platform reports."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info(threads: int) -> dict[str, Any]:
    """``{cpu, cores, usable_cores, torch_threads, torch, python, host, load_average}``; the load
    average (1, 5, 15 min) says how much other work shared the CPU (timings depend on it)."""
    import torch

    return {"cpu": cpu_model(), "cores": os.cpu_count(), "usable_cores": len(os.sched_getaffinity(0)),
            "torch_threads": threads, "torch": torch.__version__, "python": platform.python_version(),
            "host": socket.gethostname(), "load_average": [round(x, 2) for x in os.getloadavg()]}
