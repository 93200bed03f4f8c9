"""Progress of long work: a tqdm bar on a terminal, and one plain line every ``JDOF_PROGRESS_SECONDS``
(default 10) elsewhere (SLURM logs, CI, pipes), with done/total, rate and ETA::

    train epoch 3: 120/252 steps (48 %), 2.10 steps/s, ETA 1 min 3 s

Both go to stderr. ``progress(total, desc, unit, ...)`` returns an object with tqdm's ``update``,
``set_postfix`` and ``close`` (and a context manager), so callers do not care which one they got.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Any, TextIO

from tqdm import tqdm


def _duration(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60} min"


class LogProgress:
    """tqdm's interface for a log: a line when ``every`` seconds have passed since the last one, and
    one at the end (done/total, rate since the start, ETA). Work shorter than ``every`` prints
    nothing (a quick command's stderr stays its one result or error line)."""

    def __init__(self, total: int | None, desc: str, unit: str, initial: int = 0, every: float = 10.0,
                 stream: TextIO | None = None, clock: Any = time.monotonic) -> None:
        self.total, self.desc, self.unit, self.n = total, desc, unit, initial
        self.every, self.stream, self.clock = every, stream or sys.stderr, clock
        self.start = self.last = clock()
        self.start_n = initial
        self.postfix = ""
        self.closed = False

    def line(self) -> str:
        elapsed = max(self.clock() - self.start, 1e-9)
        rate = (self.n - self.start_n) / elapsed
        head = f"{self.desc}: {self.n}"
        if self.total:
            head += f"/{self.total} {self.unit}s ({100 * self.n / self.total:.0f} %)"
        else:
            head += f" {self.unit}s"
        head += f", {rate:.2f} {self.unit}s/s"
        if self.total and rate > 0 and self.n < self.total:
            head += f", ETA {_duration((self.total - self.n) / rate)}"
        return head + (f"; {self.postfix}" if self.postfix else "")

    def update(self, n: int = 1) -> None:
        self.n += n
        now = self.clock()
        if now - self.last >= self.every:
            self.last = now
            print(self.line(), file=self.stream, flush=True)

    def set_postfix(self, refresh: bool = False, **values: Any) -> None:
        self.postfix = ", ".join(f"{k} {v}" for k, v in values.items())

    def close(self) -> None:
        if not self.closed and self.n > self.start_n and self.clock() - self.start >= self.every:
            print(self.line(), file=self.stream, flush=True)
        self.closed = True

    def __enter__(self) -> "LogProgress":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def progress(total: int | None, desc: str, unit: str, initial: int = 0, show: bool = True,
             leave: bool = True) -> Any:
    """A tqdm bar when stderr is a terminal, else a :class:`LogProgress`; ``show: False`` (e.g. a
    non-zero DDP rank) gives a silent one."""
    if not show:
        return tqdm(total=total, initial=initial, disable=True)
    if sys.stderr.isatty():
        return tqdm(total=total, initial=initial, desc=desc, unit=unit, file=sys.stderr, leave=leave)
    every = float(os.environ.get("JDOF_PROGRESS_SECONDS", "10"))
    return LogProgress(total, desc, unit, initial, every)
