"""A train entry's ``summary.json``: the one reader (``jdof-pipe results``, the report); the writer
is :func:`jdof_pipe.train.outputs.summary`. Keys::

    method, bilateral, epochs, steps            the run
    first_epoch, final_epoch, per_epoch         epoch means of the loss terms ({term: value})
    mask_entries                                {epoch: segment key the epoch trained on}
    produces                                    [[stage, key]] entries its mask refreshes built
    probe                                       the loss probe's record, or null
"""

from __future__ import annotations

import json
from typing import Any

from jdof_pipe.cache.entry import Entry
from jdof_pipe.errors import UserError

NAME = "summary.json"
KEYS = ("method", "bilateral", "epochs", "steps", "first_epoch", "final_epoch", "per_epoch", "mask_entries",
        "produces", "probe")


def read_train_summary(entry: Entry) -> dict[str, Any] | None:
    """The summary of a train (or train-baseline) entry; None when it has none (not complete yet).
    A file that is not the JSON the trainer wrote is a :class:`UserError` naming it."""
    path = entry.file(NAME)
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{path}: unreadable train summary ({type(exc).__name__})") from None
    missing = [k for k in KEYS if not isinstance(data, dict) or k not in data]
    if missing:
        raise UserError(f"{path}: not a train summary (missing {', '.join(missing)})")
    return data
