"""The metrics log: one CSV row per optimiser step, and the same figures as TensorBoard scalars
when given a :class:`~jdof_pipe.train.tensorboard_log.TensorBoardLog`.

Columns: epoch, step, every loss term, total, regions per sample (k + 1), the three learning
rates, samples/s, the fraction of the step spent waiting for data, and the mask entry (segment
key; ``-`` for the monodepth2 baseline) the epoch trains on. On resume the file is cut back to the
rows the checkpoint knew about, so a killed run's extra rows never appear twice.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Any

from jdof_pipe.atomic import write_text
from jdof_pipe.train.tensorboard_log import TensorBoardLog

COLUMNS = ("epoch", "step", "ph", "flow_dp", "flow_net", "smooth", "total", "regions_per_sample",
           "lr_depth", "lr_pose", "lr_flow", "samples_per_s", "data_wait", "mask_entry")
LOSS_TERMS = ("ph", "flow_dp", "flow_net", "smooth", "total")


def read_metrics(path: Path) -> list[dict[str, Any]]:
    """Rows of a metrics CSV with numbers parsed (``mask_entry`` stays a string)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return [{k: _parse(k, v) for k, v in r.items()} for r in rows]


def _parse(column: str, value: str) -> Any:
    if column == "mask_entry" or value == "":
        return value
    return int(value) if column in ("epoch", "step") else float(value)


class MetricsLog:
    """Append-only CSV (and optional TensorBoard) writer; ``keep`` rows of an existing file survive.
    ``tensorboard``: the events folder (None = no events); it starts at the kept rows' last step."""

    def __init__(self, path: Path, keep: int = 0, tensorboard: Path | None = None) -> None:
        self.path = Path(path)
        old = read_metrics(self.path)[:keep] if keep and self.path.is_file() else []
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(old)
        write_text(self.path, buf.getvalue())
        self.rows = len(old)
        self._file = open(self.path, "a", newline="")
        self._csv = csv.DictWriter(self._file, fieldnames=COLUMNS, lineterminator="\n")
        self.tb = TensorBoardLog(tensorboard, purge_step=self.rows + 1) if tensorboard else None

    def append(self, row: dict[str, Any]) -> None:
        self._csv.writerow({k: row.get(k, "") for k in COLUMNS})
        self._file.flush()
        self.rows += 1
        if self.tb is not None:
            self.tb.scalars({k: row[k] for k in COLUMNS[2:-1] if isinstance(row.get(k), float)}, row["step"])

    def sync(self) -> None:
        """Make the rows so far durable (before a checkpoint records their count)."""
        self._file.flush()
        os.fsync(self._file.fileno())
        if self.tb is not None:
            self.tb.flush()

    def close(self) -> None:
        """Close the CSV and the events (again: a no-op)."""
        if not self._file.closed:
            self._file.close()
        if self.tb is not None:
            self.tb.close()
            self.tb = None
