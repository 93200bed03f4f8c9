"""Which samples each optimiser step trained on (train param ``sample_log``): ``work/samples.csv``
with one row per sample, ``epoch,step,rank,key,padded``, gathered to rank 0 after every step (a
collective: every rank calls :meth:`SampleLog.record`) and copied to the entry's ``samples.csv`` at
the end. An audit of the data order: a resumed run, on any world size, continues the file from the
checkpoint's step (rows of steps after it, left by a killed attempt, are dropped first).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Sequence

from jdof_pipe.atomic import write_text
from jdof_pipe.train.ddp import DistEnv, gather_objects

HEADER = ("epoch", "step", "rank", "key", "padded")


def read_samples(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


class SampleLog:
    """Rank 0 appends; every rank takes part in the gather. ``upto``: the checkpoint's step."""

    def __init__(self, path: Path, env: DistEnv, upto: int) -> None:
        self.path, self.env = path, env
        if env.is_main:
            rows = [r for r in read_samples(path) if int(r["step"]) <= upto] if path.is_file() else []
            write_text(path, ",".join(HEADER) + "\n" + "".join(
                ",".join(r[h] for h in HEADER) + "\n" for r in rows))

    def record(self, epoch: int, step: int, keys: Sequence[str], padded: Sequence[bool]) -> None:
        """The rows of one step: every rank's ``keys`` (with their ``padded`` flags), rank order."""
        everyone = gather_objects(self.env, [list(keys), [bool(p) for p in padded]])
        if not self.env.is_main:
            return
        with open(self.path, "a", newline="") as f:
            w = csv.writer(f)
            for rank, (ks, ps) in enumerate(everyone):
                w.writerows([epoch, step, rank, k, int(p)] for k, p in zip(ks, ps))
