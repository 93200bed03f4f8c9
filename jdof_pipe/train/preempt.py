"""Preemption of a running training: SIGUSR2 -> checkpoint at the next step boundary -> exit 75.

On a cluster ``#SBATCH --signal=B:USR2@S`` warns the batch shell, whose trap forwards SIGUSR2 to
every process of the job steps (torchrun's launcher ignores it; its workers receive it); locally
``kill -USR2 PID`` does the same to ``jdof-pipe run train``. The handler only sets a flag. At
each optimiser-step boundary every rank calls :meth:`PreemptFlag.agreed` (an all_reduce MAX under
torch.distributed, so one signalled rank stops them all at the same step); when it says yes the
trainer writes its work checkpoint, rank 0 writes :data:`MARKER` and prints one line, every rank
passes a barrier and raises :class:`Preempted`: a ``SystemExit`` with code :data:`EXIT_CODE`, so the
runner discards the part's staging and the cache entry stays incomplete; a rerun resumes.
"""

from __future__ import annotations

import signal
import sys
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator

if TYPE_CHECKING:  # pragma: no cover
    from jdof_pipe.train.ddp import DistEnv

SIGNAL = signal.SIGUSR2
#: EX_TEMPFAIL (sysexits.h): preempted, the checkpoint is saved, run the same command again
EXIT_CODE = 75
#: in the entry's ``work/`` folder: this attempt stopped on the signal (holds the one-line message)
MARKER = "preempted"


class Preempted(SystemExit):
    """Raised by every rank once the preemption checkpoint is on disk (exit code 75)."""

    def __init__(self, message: str) -> None:
        super().__init__(EXIT_CODE)
        self.message = message


class PreemptFlag:
    """Set by the signal handler and by nothing else; sticky until the process ends."""

    def __init__(self, signum: int = SIGNAL) -> None:
        self.signum = signum
        self.received = False

    def handler(self, signum: int, frame: Any) -> None:
        self.received = True  # async-signal context: set the flag, nothing more

    @property
    def signal_name(self) -> str:
        return signal.Signals(self.signum).name

    def agreed(self, env: DistEnv) -> bool:
        """Whether any rank got the signal: a collective under torch.distributed (every rank calls
        it at the same step), the local flag in one process."""
        if not env.distributed:
            return self.received
        import torch
        import torch.distributed as dist

        device = env.device if env.device.type == "cuda" else torch.device("cpu")
        flag = torch.tensor([1 if self.received else 0], dtype=torch.int32, device=device)
        dist.all_reduce(flag, op=dist.ReduceOp.MAX)
        return bool(flag.item())


@contextmanager
def catching(signum: int = SIGNAL) -> Iterator[PreemptFlag]:
    """Install the flag-setting handler for the block and restore the previous one after (the
    signal can only be caught in the main thread: elsewhere the flag is never set)."""
    flag = PreemptFlag(signum)
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return
    previous = signal.signal(signum, flag.handler)
    try:
        yield flag
    finally:
        signal.signal(signum, previous if previous is not None else signal.SIG_DFL)


def ignore_in_worker(worker_id: int) -> None:
    """DataLoader ``worker_init_fn``: a worker process ignores the signal (the trainer handles it)."""
    signal.signal(SIGNAL, signal.SIG_IGN)


def message(flag: PreemptFlag, epoch: int, step: int, checkpoint: Path) -> str:
    """The one line a preempted run prints."""
    return (f"train: preempted ({flag.signal_name}) at epoch {epoch} step {step}; "
            f"checkpoint saved to {checkpoint}; rerun to resume")


def announce(text: str, work: Path, is_main: bool) -> None:
    """Rank 0: write ``work/preempted`` (for the sbatch script) and print ``text`` on stderr."""
    if not is_main:
        return
    from tqdm import tqdm

    from jdof_pipe.atomic import write_text

    write_text(work / MARKER, text + "\n")
    tqdm.write(text, file=sys.stderr)
    sys.stderr.flush()


def clear_marker(work: Path, is_main: bool) -> None:
    """Rank 0, at the start of an attempt and once complete: drop a previous attempt's marker."""
    if is_main:
        (work / MARKER).unlink(missing_ok=True)
