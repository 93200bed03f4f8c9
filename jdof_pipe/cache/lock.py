"""Advisory per-part locks (``fcntl.flock``): two processes never build the same part at once.

A lock dies with its process (kill -9 included), so a crash never leaves a stale lock behind.
"""

from __future__ import annotations

import fcntl
from pathlib import Path
from typing import IO


class PartLock:
    """Non-blocking exclusive lock on ``<entry>/.locks/<name>.lock``; ``acquired`` says if we got it."""

    def __init__(self, path: Path, blocking: bool = False) -> None:
        self.path = path
        self.blocking = blocking
        self.acquired = False
        self._fh: IO[bytes] | None = None

    def __enter__(self) -> "PartLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "ab")
        flags = fcntl.LOCK_EX | (0 if self.blocking else fcntl.LOCK_NB)
        try:
            fcntl.flock(self._fh.fileno(), flags)
            self.acquired = True
        except BlockingIOError:
            self.acquired = False
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fh is not None:
            if self.acquired:
                fcntl.flock(self._fh.fileno(), fcntl.LOCK_UN)
            self._fh.close()

