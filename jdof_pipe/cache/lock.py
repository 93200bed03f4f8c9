"""Advisory per-part locks (``fcntl.flock``): two processes never build the same part at once.

A lock dies with its process (kill -9 included), so a crash never leaves a stale lock behind.
Where the filesystem has no flock (some network mounts answer ENOLCK or EOPNOTSUPP) the lock is
taken as granted and the marker protocol alone keeps the cache correct: a part is complete only once
its marker is written, after its files, and two builders of one part write the same bytes.
"""

from __future__ import annotations

import errno
import fcntl
from pathlib import Path
from typing import IO


NO_FLOCK = (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL)


class PartLock:
    """Non-blocking exclusive lock on ``<entry>/.locks/<name>.lock``; ``acquired`` says if we got it."""

    def __init__(self, path: Path, blocking: bool = False) -> None:
        self.path = path
        self.blocking = blocking
        self.acquired = False
        self.advisory = True  # False where the filesystem has no flock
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
        except OSError as exc:
            if exc.errno not in NO_FLOCK:
                raise
            self.acquired, self.advisory = True, False  # no flock here: the marker protocol decides
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fh is not None:
            if self.acquired and self.advisory:
                fcntl.flock(self._fh.fileno(), fcntl.LOCK_UN)
            self._fh.close()

