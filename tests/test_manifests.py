"""The bundled manifests validate and plan: the demo always, the real-data ones against the shared
real KITTI/Cityscapes samples' layout (JDOF_REAL_DATA)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess[str]:
    import os

    return subprocess.run([sys.executable, "-m", "jdof_pipe.cli.main", *args], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, timeout=120)


def test_demo_manifest_validates_and_plans(tmp_path: Path) -> None:
    m = ROOT / "manifests/synthetic-demo.yaml"
    assert _cli("validate", str(m)).returncode == 0
    plan = json.loads(_cli("plan", "-m", str(m), "--cache-root", str(tmp_path), "--json").stdout)
    assert [s["stage"] for s in plan["stages"]][:4] == ["synth", "shard", "flow", "segment"]
    assert all(s["state"] == "missing" for s in plan["stages"])


@pytest.mark.parametrize("name, stages", [
    ("kitti-eigen-zhou.yaml", ["shard", "flow", "segment", "train", "export-gt", "evaluate-depth", "report"]),
    ("kitti-cityscapes-pretrain.yaml", ["shard", "flow", "segment", "train"]),
    ("kitti-sample.yaml", ["shard", "flow", "segment"]),
])
def test_real_data_manifests(real_data: Path, tmp_path: Path, name: str, stages: list[str]) -> None:
    env = {"KITTI_RAW": str(real_data / "kitti_raw"), "MONODEPTH2_SPLITS": str(real_data / "monodepth2_splits"),
           "CITYSCAPES": str(real_data / "cityscapes"), "JDOF_REAL_DATA": str(real_data)}
    m = ROOT / "manifests" / name
    res = _cli("validate", str(m), env=env)
    assert res.returncode == 0, res.stderr
    res = _cli("plan", "-m", str(m), "--cache-root", str(tmp_path), "--json", env=env)
    assert res.returncode == 0, res.stderr
    assert [s["stage"] for s in json.loads(res.stdout)["stages"]] == stages
    if "${KITTI_RAW}" in m.read_text():  # a wrong data root: exit 2 naming the path
        bare = _cli("validate", str(m), env={**env, "KITTI_RAW": str(tmp_path / "nope")})
        assert bare.returncode == 2 and str(tmp_path / "nope") in bare.stderr and "Traceback" not in bare.stderr
