"""Input checks shared by the metric functions, and the error they raise.

A metric's inputs usually come from files a user supplied (GT maps, predictions), so a bad array
is a user's mistake: :class:`MetricInputError` is both a :class:`~jdof_pipe.errors.UserError`
(the CLI prints one line, exit 2) and a :class:`ValueError` (what a plain-Python caller expects).
The functions take an optional ``sample`` name that goes into the message; a stage passes the
sample key or file so that the message names it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from jdof_pipe.errors import UserError


class MetricInputError(UserError, ValueError):
    """An array handed to a metric has the wrong shape, is empty or holds impossible values."""


def where(sample: str | None) -> str:
    """The message suffix that names the sample, e.g. ``" (sample 2011_09_26/0000000005)"``."""
    return f" (sample {sample})" if sample else ""


def as_float64(name: str, a: ArrayLike, sample: str | None) -> np.ndarray:
    """``a`` as a float64 array; raises :class:`MetricInputError` when it is not numeric."""
    arr = np.asarray(a)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise MetricInputError(f"{name} must be a numeric array, got dtype {arr.dtype}{where(sample)}")
    return arr.astype(np.float64, copy=False)


def as_mask(name: str, a: ArrayLike, shape: tuple[int, ...], sample: str | None) -> np.ndarray:
    """``a`` as a bool array of ``shape``: bool dtype, or integers that are all 0 or 1."""
    arr = np.asarray(a)
    if arr.shape != shape:
        raise MetricInputError(f"{name} has shape {arr.shape}, expected {shape}{where(sample)}")
    if arr.dtype == bool:
        return arr
    if np.issubdtype(arr.dtype, np.integer) and np.isin(arr, (0, 1)).all():
        return arr.astype(bool)
    raise MetricInputError(f"{name} must be a boolean mask (or 0/1 integers), got dtype {arr.dtype}"
                           f"{where(sample)}")
