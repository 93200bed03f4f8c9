"""Manifest validation: each mistake is one line naming file, line, key path and what was expected."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from jdof_pipe.errors import UserError
from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from tests.toy_stages import COUNT, TOTAL

REG = Registry({"count": COUNT, "total": TOTAL})


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "m.yaml"
    p.write_text(text)
    return p


def _error(tmp_path: Path, text: str) -> str:
    with pytest.raises(UserError) as exc:
        load_manifest(_write(tmp_path, text), REG)
    return str(exc.value)


def test_unknown_param_key_names_key_and_line(tmp_path: Path) -> None:
    msg = _error(tmp_path, "seed: 1\nstages:\n  count:\n    params:\n      n: 3\n      scael: 2\n")
    assert msg.startswith(f"{tmp_path / 'm.yaml'}:6: stages.count.params.scael: unknown key")
    assert "scale" in msg  # the expected keys are listed


def test_wrong_type_names_expected(tmp_path: Path) -> None:
    msg = _error(tmp_path, "stages:\n  count:\n    params:\n      n: three\n")
    assert ":4: stages.count.params.n: expected int, got str 'three'" in msg


def test_bool_is_not_an_int(tmp_path: Path) -> None:
    assert "expected int" in _error(tmp_path, "stages:\n  count:\n    params:\n      n: true\n")


def test_unknown_stage_and_resource(tmp_path: Path) -> None:
    assert ":2: stages.cuont: unknown stage" in _error(tmp_path, "stages:\n  cuont: {}\n")
    msg = _error(tmp_path, "stages:\n  count:\n    resources:\n      gpu: 1\n")
    assert ":4: stages.count.resources.gpu: unknown key" in msg and "gpus" in msg


def test_missing_dataset_root_names_the_path(tmp_path: Path) -> None:
    msg = _error(tmp_path, "datasets:\n  kitti:\n    format: kitti_raw\n    root: /nonexistent/kitti\n")
    assert ":4: datasets.kitti.root: path does not exist: /nonexistent/kitti" in msg


def test_relative_paths_and_env_vars(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "data").mkdir()
    (tmp_path / "split.txt").write_text("a 1 l\n")
    monkeypatch.setenv("MY_DATA", str(tmp_path / "data"))
    m = load_manifest(_write(tmp_path, "datasets:\n  k: {format: kitti_raw, root: '${MY_DATA}'}\n"
                                       "splits:\n  train: split.txt\ncache_root: c\n"), REG)
    assert m.datasets["k"].root == tmp_path / "data"
    assert m.splits["train"] == tmp_path / "split.txt" and m.cache_root == tmp_path / "c"
    monkeypatch.delenv("MY_DATA")
    assert "${MY_DATA} is not set" in _error(tmp_path, "datasets:\n  k: {format: kitti_raw, root: '${MY_DATA}'}\n")


def test_cache_root_precedence(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    p = _write(tmp_path, "cache_root: from-manifest\n")
    assert load_manifest(p, REG).cache_root == tmp_path / "from-manifest"
    monkeypatch.setenv("JDOF_CACHE", str(tmp_path / "from-env"))
    assert load_manifest(p, REG).cache_root == tmp_path / "from-env"
    assert load_manifest(p, REG, tmp_path / "from-flag").cache_root == tmp_path / "from-flag"


def test_malformed_yaml_has_a_line(tmp_path: Path) -> None:
    msg = _error(tmp_path, "stages:\n  count: {params: [1, 2\n")
    assert "malformed YAML" in msg and f"{tmp_path / 'm.yaml'}:" in msg


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "jdof_pipe.cli.main", *args], capture_output=True, text=True)


def test_cli_validate_misspelt_key_exit_2_no_traceback(tmp_path: Path) -> None:
    p = _write(tmp_path, "name: demo\nseeed: 3\n")
    res = _cli("validate", str(p))
    assert res.returncode == 2
    assert res.stderr.strip() == f"error: {p}:2: seeed: unknown key (expected one of: name, cache_root, seed, " \
        "deterministic, workers, datasets, splits, stages, ablation)"
    assert "Traceback" not in res.stderr + res.stdout


def test_cli_validate_missing_path_exit_2(tmp_path: Path) -> None:
    p = _write(tmp_path, "datasets:\n  kitti: {format: kitti_raw, root: /no/such/kitti}\n")
    res = _cli("validate", str(p))
    assert res.returncode == 2 and "/no/such/kitti" in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
