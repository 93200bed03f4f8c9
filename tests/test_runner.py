"""The runner: skips complete entries, builds only missing parts, shards disjointly, atomic parts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from jdof_pipe.cache.entry import FINAL
from jdof_pipe.errors import UserError
from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.state import node_state
from tests.toy_stages import COUNT, TOTAL

REG = Registry({"count": COUNT, "total": TOTAL})


def _manifest(tmp_path: Path, n: int = 5, cache: str = "cache"):
    m = tmp_path / "m.yaml"
    m.write_text(yaml.safe_dump({"cache_root": cache, "stages": {"count": {"params": {"n": n}}, "total": {}}}))
    return load_manifest(m, REG)


def _quiet(_: str) -> None:
    pass


def test_full_run_then_noop(tmp_path: Path) -> None:
    man = _manifest(tmp_path)
    reps = run(man, REG, workers=1, echo=_quiet)
    assert [len(r.built) for r in reps] == [5, 1]
    nodes = resolve(man, REG)
    assert json.loads(nodes["total"].entry.file("total.json").read_text()) == {"total": 0 + 1 + 2 + 3 + 4}
    assert str(node_state(nodes["count"])) == "done"
    again = run(man, REG, workers=1, echo=_quiet)
    assert [len(r.built) for r in again] == [0, 0] and all(r.complete for r in again)


def test_partial_entry_builds_only_missing_parts(tmp_path: Path) -> None:
    man = _manifest(tmp_path)
    run(man, REG, ["count"], shard_index=0, num_shards=2, workers=1, echo=_quiet)  # parts 0, 2, 4
    node = resolve(man, REG)["count"]
    assert node.entry.done_parts() == {"000", "002", "004"}
    assert str(node_state(node)) == "partial 3 of 5"
    before = {p: node.entry.marker(p)["created"] for p in node.entry.done_parts()}
    mtimes = {p: node.entry.file(f"numbers/{p}.json").stat().st_mtime_ns for p in before}
    rep = run(man, REG, ["count"], workers=1, echo=_quiet)[0]
    assert sorted(rep.built) == ["001", "003"] and rep.skipped == 3 and rep.complete
    assert {p: node.entry.file(f"numbers/{p}.json").stat().st_mtime_ns for p in before} == mtimes
    assert {p: node.entry.marker(p)["created"] for p in before} == before


def test_disjoint_shards_equal_single_run(tmp_path: Path) -> None:
    single = _manifest(tmp_path, cache="single")
    sharded = _manifest(tmp_path, cache="sharded")
    run(single, REG, ["count"], workers=1, echo=_quiet)
    for i in range(3):
        run(sharded, REG, ["count"], shard_index=i, num_shards=3, workers=1, echo=_quiet)
    a, b = resolve(single, REG)["count"].entry, resolve(sharded, REG)["count"].entry
    assert a.key == b.key and a.is_complete() and b.is_complete()
    assert a.files() == b.files() and a.marker(FINAL)["files"] == b.marker(FINAL)["files"]


def test_sharded_run_refuses_incomplete_upstream(tmp_path: Path) -> None:
    man = _manifest(tmp_path)
    with pytest.raises(UserError, match="not complete"):
        run(man, REG, ["total"], shard_index=0, num_shards=2, workers=1, echo=_quiet)


def test_crashed_part_leaves_no_marker_and_is_rebuilt(tmp_path: Path) -> None:
    import dataclasses

    def boom(ctx, part, w):
        if part == "002":
            w.path(f"numbers/{part}.json").write_text("half")
            raise RuntimeError("simulated crash")
        COUNT.run_part(ctx, part, w)

    reg = Registry({"count": dataclasses.replace(COUNT, run_part=boom), "total": TOTAL})
    man = _manifest(tmp_path)
    with pytest.raises(RuntimeError):
        run(man, reg, ["count"], workers=1, echo=_quiet)
    entry = resolve(man, reg)["count"].entry
    assert entry.done_parts() == {"000", "001"}
    assert not entry.file("numbers/002.json").exists()  # the staged half file never became visible
    assert not any((entry.path / ".staging").iterdir())
    rep = run(man, REG, ["count"], workers=1, echo=_quiet)[0]
    assert sorted(rep.built) == ["002", "003", "004"] and rep.complete
    assert entry.verify() == []


def test_verify_names_a_changed_file(tmp_path: Path) -> None:
    man = _manifest(tmp_path)
    run(man, REG, ["count"], workers=1, echo=_quiet)
    entry = resolve(man, REG)["count"].entry
    entry.file("numbers/003.json").write_text('{"tampered": true}')
    entry.file("numbers/001.json").unlink()
    bad = dict(entry.verify())
    assert bad == {str(entry.file("numbers/003.json")): "checksum mismatch",
                   str(entry.file("numbers/001.json")): "missing"}


def test_force_rebuilds_only_the_target(tmp_path: Path) -> None:
    man = _manifest(tmp_path)
    run(man, REG, workers=1, echo=_quiet)
    reps = run(man, REG, ["total"], force=True, workers=1, echo=_quiet)
    assert [len(r.built) for r in reps] == [0, 1]


def test_repair_rebuilds_only_the_damaged_part(tmp_path: Path) -> None:
    man = _manifest(tmp_path)
    run(man, REG, ["count"], workers=1, echo=_quiet)
    entry = resolve(man, REG)["count"].entry
    good = entry.file("numbers/001.json").read_bytes()
    entry.file("numbers/003.json").write_text("garbage")
    assert entry.repair() == ["003"]
    assert entry.marker(FINAL) is None  # finalize read every part: it runs again
    assert not entry.is_complete() and entry.done_parts() == {"000", "001", "002", "004"}
    rep = run(man, REG, ["count"], workers=1, echo=_quiet)[0]
    assert rep.built == ["003"] and rep.complete and entry.verify() == []
    assert entry.file("numbers/001.json").read_bytes() == good
    assert json.loads(entry.file("sum.json").read_text()) == {"sum": 10}
    assert entry.repair() == []
