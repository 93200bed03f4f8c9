"""Cache keys change when params, inputs or the code version change, and only then."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import yaml

from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from tests.toy_stages import COUNT, TOTAL


def _keys(tmp_path: Path, stages_section: dict, count=COUNT, total=TOTAL) -> dict[str, str]:
    m = tmp_path / "m.yaml"
    m.write_text(yaml.safe_dump({"cache_root": "cache", "stages": stages_section}))
    reg = Registry({"count": count, "total": total})
    return {n: node.key for n, node in resolve(load_manifest(m, reg), reg).items()}


def test_same_inputs_same_key(tmp_path: Path) -> None:
    a = _keys(tmp_path, {"total": {}})
    b = _keys(tmp_path, {"total": {"params": {"offset": 0}}})  # explicit default == implicit
    assert a == b and set(a) == {"count", "total"}


def test_param_change_changes_stage_and_downstream(tmp_path: Path) -> None:
    base = _keys(tmp_path, {"total": {}})
    changed = _keys(tmp_path, {"total": {}, "count": {"params": {"scale": 2}}})
    assert changed["count"] != base["count"]
    assert changed["total"] != base["total"]  # the input key changed


def test_downstream_param_leaves_upstream_key(tmp_path: Path) -> None:
    base = _keys(tmp_path, {"total": {}})
    changed = _keys(tmp_path, {"total": {"params": {"offset": 5}}})
    assert changed["count"] == base["count"] and changed["total"] != base["total"]


def test_code_version_changes_key(tmp_path: Path) -> None:
    base = _keys(tmp_path, {"total": {}})
    bumped = _keys(tmp_path, {"total": {}}, count=dataclasses.replace(COUNT, version="2"))
    assert bumped["count"] != base["count"] and bumped["total"] != base["total"]


def test_resources_do_not_change_key(tmp_path: Path) -> None:
    base = _keys(tmp_path, {"total": {}})
    other = _keys(tmp_path, {"total": {"resources": {"cpus": 8, "mem": "64G"}}})
    assert other == base
