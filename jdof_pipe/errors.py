"""The project's exception type for mistakes a user can cause.

A :class:`UserError` reaches the CLI as one line on stderr and exit code 2, with no traceback.
Anything else is a bug and raises normally.
"""

from __future__ import annotations


class UserError(Exception):
    """Bad usage or bad input: a manifest, a path, a corrupt or mis-shaped file.

    The message must name the file, the key or the sample at fault.
    """


class StageFailed(Exception):
    """A stage's part raised; the CLI maps this to exit code 1."""


class Interrupted(BaseException):
    """SIGTERM (``scancel``, SLURM's time limit) arrived: unwinds like ``KeyboardInterrupt`` does for
    SIGINT, so every ``finally`` runs and no temp file is promoted. The CLI exits 128 + signum."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum
