"""Shared fixtures: paths, the real-data location (skip with a reason when unset), CLI runner."""

from __future__ import annotations

import os
from pathlib import Path

# One thread per test process: CI has 2 cores, and oversubscribed torch/OpenCV threads make small
# tensor ops 10-50x slower. Set before any test module imports torch or cv2.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def real_data() -> Path:
    """``$JDOF_REAL_DATA`` (the shared KITTI/Cityscapes samples); skips the test when unset."""
    value = os.environ.get("JDOF_REAL_DATA")
    if not value:
        pytest.skip("JDOF_REAL_DATA is not set (point it at shared/real-data to run real-data tests)")
    path = Path(value)
    if not path.is_dir():
        pytest.skip(f"JDOF_REAL_DATA={value} is not a directory")
    return path


@pytest.fixture(autouse=True)
def _isolated_cache_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("JDOF_CACHE", raising=False)
    monkeypatch.setenv("JDOF_MIRROR", str(tmp_path / "mirror"))  # remote caches' mirrors: never ~/.cache
    monkeypatch.delenv("SLURM_ARRAY_TASK_ID", raising=False)
    monkeypatch.delenv("SLURM_ARRAY_TASK_COUNT", raising=False)


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """One intra-op thread for torch tests (restored afterwards): on the shared 2-core machine, spinning
    threads made small-tensor tests up to 50x slower. Never imports torch for tests that don't use it."""
    import sys

    torch = sys.modules.get("torch")
    if torch is None:
        yield
        return
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture()
def tiny_nets() -> dict:
    """A fresh copy of the smallest network config (``tests.helpers.TINY_NETS``)."""
    from tests.helpers import nets

    return nets("tiny")


@pytest.fixture()
def stage_nets() -> dict:
    """A fresh copy of the stage-level tests' network config (``tests.helpers.STAGE_NETS``)."""
    from tests.helpers import nets

    return nets("stage")


@pytest.fixture(scope="module")
def s3_server():
    """A real S3 endpoint: moto's server in its own process on 127.0.0.1 (a free port), stopped by
    PID after the module. Yields its URL; ``s3_env`` points the AWS variables at it."""
    from tests.s3server import MotoServer

    with MotoServer() as server:
        yield server


@pytest.fixture()
def s3_env(s3_server, monkeypatch: pytest.MonkeyPatch):
    """The AWS variables of ``s3_server`` in this test's environment (and its subprocesses')."""
    for name, value in s3_server.env().items():
        monkeypatch.setenv(name, value)
    return s3_server
