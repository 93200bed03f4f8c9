"""Running the real CLI from a benchmark and finding the entries a ``run`` built."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def cli(*args: str) -> str:
    """``jdof-pipe ARGS`` in this interpreter; its stdout, or exit with its stderr's tail."""
    res = subprocess.run([sys.executable, "-m", "jdof_pipe.cli.main", *args], capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"jdof-pipe {' '.join(args)} failed:\n{res.stderr[-2000:]}")
    return res.stdout


def entry_of(cache: Path, stage: str, run_out: str) -> Path:
    """The folder of ``stage``'s entry, from ``run``'s ``STAGE KEY: ...`` lines."""
    key = next(line.split()[1].rstrip(":") for line in run_out.splitlines() if line.startswith(f"{stage} "))
    return cache / stage / key
