"""Job states of submitted stages, from ``squeue`` (and ``scontrol`` as a fallback); no accounting DB.

``squeue --states=all`` lists queued, running and recently finished jobs (kept for the controller's
``MinJobAge``, 300 s by default), one line per array task with ``--array``. A job squeue no longer
knows is asked of ``scontrol show job``; one neither knows is ``GONE`` (finished long ago: the
entry's cache state and the task logs tell the rest).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from collections import Counter
from dataclasses import dataclass, field

#: States in which a job (or array task) will still run or is running.
ACTIVE = frozenset({"PENDING", "CONFIGURING", "RUNNING", "COMPLETING", "SUSPENDED", "REQUEUED", "REQUEUE_HOLD",
                    "REQUEUE_FED", "RESIZING", "SIGNALING", "STAGE_OUT", "RESV_DEL_HOLD"})
GONE = "GONE"


@dataclass(frozen=True)
class JobState:
    """``tasks``: ``{task id ("" for a non-array job): state}``; ``source``: squeue, scontrol or none."""

    job_id: str
    tasks: dict[str, str] = field(default_factory=dict)
    source: str = "none"

    @property
    def active(self) -> bool:
        return any(s in ACTIVE for s in self.tasks.values())

    def summary(self) -> str:
        """``"2 RUNNING, 3 PENDING"``, or ``GONE``."""
        if not self.tasks:
            return GONE
        counts = Counter(self.tasks.values())
        return ", ".join(f"{n} {s}" for s, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def _run(cmd: list[str]) -> subprocess.CompletedProcess[str] | None:
    if shutil.which(cmd[0]) is None:
        return None
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return None


def parse_squeue(text: str, job_id: str) -> dict[str, str]:
    """Lines ``<id>[_<task>]|<STATE>`` (``squeue -o %i|%T``) -> ``{task: state}`` for ``job_id``."""
    out: dict[str, str] = {}
    for line in text.splitlines():
        ident, _, state = line.strip().partition("|")
        base, _, task = ident.partition("_")
        if base == job_id and state:
            out[task] = state.split()[0]
    return out


def parse_scontrol(text: str) -> dict[str, str]:
    """``scontrol show job -o`` records -> ``{task: state}`` (a pending range ``3-5%2`` is expanded)."""
    out: dict[str, str] = {}
    for line in text.splitlines():
        fields = dict(m.groups() for m in re.finditer(r"(\w+)=(\S*)", line))
        if "JobState" not in fields:
            continue
        task = fields.get("ArrayTaskId", "")
        for t in _expand(task):
            out[t] = fields["JobState"]
    return out


def _expand(spec: str) -> list[str]:
    if not spec or spec == "N/A":
        return [""]
    ids: list[str] = []
    for piece in spec.split("%")[0].split(","):
        lo, _, hi = piece.partition("-")
        ids += [str(i) for i in range(int(lo), int(hi) + 1)] if hi else [lo]
    return ids


def job_state(job_id: str, squeue: str = "squeue", scontrol: str = "scontrol") -> JobState:
    """The state of every task of ``job_id``."""
    res = _run([squeue, "-h", "--array", "--states=all", "-o", "%i|%T", "-j", job_id])
    if res is not None and res.returncode == 0:
        tasks = parse_squeue(res.stdout, job_id)
        if tasks:
            return JobState(job_id, tasks, "squeue")
    res = _run([scontrol, "show", "job", "-o", job_id])
    if res is not None and res.returncode == 0:
        tasks = parse_scontrol(res.stdout)
        if tasks:
            return JobState(job_id, tasks, "scontrol")
    return JobState(job_id)
