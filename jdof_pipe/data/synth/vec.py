"""Row-wise 3-vector helpers that avoid BLAS (small matmuls on shared cores are slow with
multi-threaded BLAS); each is exact float64 arithmetic in a fixed order."""

from __future__ import annotations

import numpy as np


def rotate(v: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``v @ R.T`` for rows ``v (N, 3)`` and one matrix ``R (3, 3)``."""
    out = np.empty(v.shape, dtype=np.float64)
    for k in range(3):
        out[:, k] = v[:, 0] * R[k, 0] + v[:, 1] * R[k, 1] + v[:, 2] * R[k, 2]
    return out


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product ``(N,)`` of ``a (N, 3)`` with ``b (N, 3)`` or ``b (3,)`` (or vice versa;
    two ``(3,)`` vectors give a scalar)."""
    if a.ndim == 1 and b.ndim == 1:
        return np.float64(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
    if a.ndim == 1:
        a, b = b, a
    if b.ndim == 1:
        return a[:, 0] * b[0] + a[:, 1] * b[1] + a[:, 2] * b[2]
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]
