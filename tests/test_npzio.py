"""Deterministic npz: byte-identical for equal arrays, readable by numpy, corrupt files named."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from jdof_pipe.errors import UserError
from jdof_pipe.npzio import load_npz, save_npz


def test_byte_identical_and_numpy_readable(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    arrays = {"b": rng.standard_normal((4, 5, 2)).astype(np.float16), "a": np.arange(7, dtype=np.uint8)}
    save_npz(tmp_path / "x.npz", arrays)
    time.sleep(2.1)  # zip timestamps have 2 s resolution: numpy's own writer would differ now
    save_npz(tmp_path / "y.npz", dict(reversed(list(arrays.items()))))
    assert (tmp_path / "x.npz").read_bytes() == (tmp_path / "y.npz").read_bytes()
    with np.load(tmp_path / "x.npz", allow_pickle=False) as z:
        assert sorted(z.files) == ["a", "b"]
        np.testing.assert_array_equal(z["b"], arrays["b"])
        assert z["b"].dtype == np.float16


def test_corrupt_file_is_named(tmp_path: Path) -> None:
    p = tmp_path / "x.npz"
    save_npz(p, {"a": np.zeros((100, 100), np.float32)}, compress=False)
    data = bytearray(p.read_bytes())
    p.write_bytes(bytes(data[: len(data) // 2]))
    with pytest.raises(UserError, match=str(p)):
        load_npz(p)
    with pytest.raises(ValueError):
        save_npz(tmp_path / "o.npz", {"o": np.array([object()], dtype=object)})
