"""Helpers shared by the tests: the tiny network configs, the tiny train world (its registry and
upstream stages), a quiet echo and the environment of a CLI subprocess. Test modules import from
here, never from each other; ``conftest.py`` hands the configs out as fixtures too.
"""

from __future__ import annotations

import copy
import os
import time
from pathlib import Path
from typing import Any

from jdof_pipe.registry import Registry
from stages.flow import STAGE as FLOW
from stages.segment import STAGE as SEGMENT
from stages.shard import STAGE as SHARD
from stages.synth import STAGE as SYNTH
from stages.train import STAGE as TRAIN

ROOT = Path(__file__).resolve().parents[1]

#: the smallest nets the unit tests of models, losses and steps run (5 levels, 3-4 channels)
TINY_NETS: dict[str, Any] = {"preset": "demo", "depth": {"widths": [3, 4, 4, 4, 4]},
                             "flow": {"widths": [3, 4, 4, 4, 4]},
                             "pose": {"widths": [2, 3, 4, 4, 4], "head_width": 4}}
#: the nets of the stage-level tests (train, evaluation, the reliability suite's world)
STAGE_NETS: dict[str, Any] = {"preset": "demo", "depth": {"widths": [4, 8, 8, 8, 8]},
                              "flow": {"widths": [4, 8, 8, 8, 8]},
                              "pose": {"widths": [4, 4, 8, 8, 8], "head_width": 8}}

#: the registry and upstream stages of the tiny train world
REG = Registry({s.name: s for s in (SYNTH, SHARD, FLOW, SEGMENT, TRAIN)})
UPSTREAM: dict[str, Any] = {
    "synth": {"params": {"width": 96, "height": 32, "drives": 2, "frames_per_drive": 6, "flow2015_pairs": 0,
                         "cityscapes_sequences": 0, "test_drives": 1}},
    "shard": {"params": {"width": 96, "height": 32, "samples_per_shard": 3}},  # 4 triplets in 2 shards
    "flow": {"params": {"batch_size": 4}},
    "segment": {"params": {"min_area": 0}},
}
#: a longer world for preemption and resume: 12 triplets in 4 shards (6 steps of 2 ranks at batch 1)
UPSTREAM_12: dict[str, Any] = {
    **UPSTREAM,
    "synth": {"params": {**UPSTREAM["synth"]["params"], "frames_per_drive": 14}},
}


def nets(kind: str = "tiny") -> dict[str, Any]:
    """A fresh copy of ``TINY_NETS`` (``tiny``) or ``STAGE_NETS`` (``stage``)."""
    return copy.deepcopy(TINY_NETS if kind == "tiny" else STAGE_NETS)


def quiet(_: str) -> None:
    pass


def cli_env() -> dict[str, str]:
    """A CLI subprocess's environment: this checkout importable, deterministic, one thread."""
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path, "JDOF_DETERMINISTIC": "1", "OMP_NUM_THREADS": "1"}


def worker_pid(launcher: int, rank: int, timeout: float = 30.0) -> int:
    """The pid of torchrun's worker ``rank``: a child of the launcher whose environment has ``RANK=rank``."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        for proc in Path("/proc").iterdir():
            if not proc.name.isdigit():
                continue
            try:
                ppid = int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])
                env = (proc / "environ").read_bytes().split(b"\0") if ppid == launcher else []
            except (OSError, IndexError, ValueError):  # gone meanwhile, or not ours to read
                continue
            if f"RANK={rank}".encode() in env:
                return int(proc.name)
        time.sleep(0.05)
    raise AssertionError(f"no torchrun worker with RANK={rank} under pid {launcher}")
