"""One row of the reliability table, and the seeds the cases draw from."""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, field
from typing import Any


@dataclass
class Result:
    """What one case did and saw. ``passed`` is decided by the case from ``observed``, never preset."""

    case: str  # stable id, e.g. "kill-shard-3"
    group: str  # "kill", "corrupt", "input", "concurrency", "security"
    action: str  # what was done, in one sentence
    expected: str
    observed: str
    passed: bool | None  # None: skipped (the environment cannot run it; ``observed`` says why)
    seed: int | None = None
    seconds: float = 0.0
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def status(self) -> str:
        return "skip" if self.passed is None else ("pass" if self.passed else "FAIL")

    def to_dict(self) -> dict[str, Any]:
        return dict(asdict(self), status=self.status)


def derive_seed(base: int, *labels: object) -> int:
    """A 31-bit seed for one case from the suite's base seed and the case's labels (stable across runs)."""
    text = ":".join(str(x) for x in (base, *labels))
    return int(hashlib.sha256(text.encode()).hexdigest()[:8], 16) & 0x7FFFFFFF


def failure(case: str, group: str, action: str, expected: str, exc: BaseException, seed: int | None = None) -> Result:
    """A row for a case whose own code raised (a suite bug or an unexpected library error)."""
    return Result(case, group, action, expected, f"the case raised {type(exc).__name__}: {str(exc)[:300]}",
                  False, seed)
