"""``plan --estimate`` and ``submit``'s estimated ``--time``: part timings recorded by a small run
project the cost of a larger one (the toy ``count`` stage sleeps a known time per part)."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import pytest
import yaml

from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.scheduler.estimate import Measure, estimate_all, project, slurm_time
from jdof_pipe.scheduler.submit import submit
from jdof_pipe.stage import Resources
from tests.helpers import quiet
from tests.slurm_fakes import fake_slurm
from tests.toy_stages import COUNT, TOTAL

REG = Registry({s.name: s for s in (COUNT, TOTAL)})
SLEEP = 0.2


def _manifest(tmp_path: Path, n: int, name: str, resources: dict | None = None):
    body = {"cache_root": "cache", "workers": 1,
            "stages": {"count": {"params": {"n": n, "sleep": SLEEP}, "resources": resources or {}}, "total": {}}}
    (tmp_path / f"{name}.yaml").write_text(yaml.safe_dump(body))
    return load_manifest(tmp_path / f"{name}.yaml", REG)


def test_markers_record_wall_and_cpu_seconds(tmp_path: Path) -> None:
    small = _manifest(tmp_path, 3, "small")
    run(small, REG, workers=1, echo=quiet)
    entry = resolve(small, REG)["count"].entry
    markers = [entry.marker(p) for p in entry.parts()]
    assert all(m["seconds"] >= SLEEP and 0 <= m["cpu_seconds"] < m["seconds"] for m in markers)  # sleep: no CPU


def test_a_small_run_projects_a_larger_one(tmp_path: Path) -> None:
    small = _manifest(tmp_path, 3, "small")
    run(small, REG, workers=1, echo=quiet)
    big = _manifest(tmp_path, 12, "big", {"cpus": 2})
    nodes = resolve(big, REG)
    est = {e.stage: e for e in estimate_all(nodes, big, nodes_n=2, cpus_per_node=4)}
    count = est["count"]
    assert count.measure is not None and count.measure.source.startswith("count/")
    assert count.measure.unit == "part" and count.measure.count == 3 and count.units == 12
    per = count.measure.wall
    assert SLEEP <= per < SLEEP + 0.15
    # 2 nodes x 4 CPUs / 2 CPUs per task = 4 tasks at once: 12 parts in 3 waves, then finalize
    assert count.wall_seconds == pytest.approx(3 * per + count.measure.final)
    assert count.per_task_seconds == pytest.approx(per + count.measure.final)
    assert est["total"].measure is not None and est["total"].measure.unit == "run" and est["total"].units == 1
    # the projection holds: run the big manifest and compare the parts' total wall time
    run(big, REG, workers=1, echo=quiet)
    entry = nodes["count"].entry
    measured = sum(entry.marker(p)["seconds"] for p in entry.parts())
    assert per * 12 == pytest.approx(measured, rel=0.25)


def test_projection_waves_and_limits() -> None:
    from jdof_pipe.resolve import Node

    m = Measure("s/k", "part", 4, wall=10.0, cpu=8.0, final=5.0)
    node = Node(COUNT, {}, {}, {}, {}, "k", None, Resources(cpus=4, max_concurrent=3))  # type: ignore[arg-type]
    e = project(node, m, 20, nodes_n=2, cpus_per_node=16)  # 8 fit, max_concurrent 3: 7 waves
    assert e.wall_seconds == 7 * 10.0 + 5.0 and e.cpu_hours == pytest.approx(20 * 8.0 / 3600)
    capped = Node(COUNT, {}, {}, {}, {}, "k", None, Resources(cpus=1, num_shards=5))  # type: ignore[arg-type]
    e = project(capped, m, 20, nodes_n=1, cpus_per_node=64)  # 5 tasks of 4 parts each, all at once
    assert e.per_task_seconds == 4 * 10.0 + 5.0 and e.wall_seconds == 4 * 10.0 + 5.0
    assert slurm_time(100.0) == "00:10:00" and slurm_time(3 * 3600.0, safety=1.5) == "04:30:00"


def test_cli_plan_estimate_prints_each_stage(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from jdof_pipe.cli.main import cli

    body = {"cache_root": "cache", "workers": 1, "datasets": {"synthetic": {"format": "synth"}},
            "stages": {"synth": {"params": {"width": 96, "height": 32, "drives": 2, "frames_per_drive": 4,
                                            "flow2015_pairs": 0, "cityscapes_sequences": 0, "test_drives": 1}}}}
    m = tmp_path / "m.yaml"
    m.write_text(yaml.safe_dump(body))
    runner = CliRunner()
    before = runner.invoke(cli, ["plan", "-m", str(m), "--estimate"])
    assert before.exit_code == 0 and "no timings recorded for this stage yet" in before.output
    assert runner.invoke(cli, ["run", "synth", "-m", str(m)]).exit_code == 0
    after = runner.invoke(cli, ["plan", "-m", str(m), "--estimate", "--nodes", "2", "--cpus-per-node", "1", "--json"])
    row = json.loads(after.output)["stages"][0]["estimate"]
    assert row["unit"] == "part" and row["units"] == 2 and row["cpu_hours"] > 0
    bad = runner.invoke(cli, ["plan", "-m", str(m), "--estimate", "--nodes", "0"])
    assert bad.exit_code == 2 and "--nodes" in bad.output


def test_submit_sets_time_from_the_estimate_unless_the_manifest_gives_one(tmp_path: Path,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", f"{fake_slurm(tmp_path / 'fake')}{os.pathsep}{os.environ['PATH']}")
    run(_manifest(tmp_path, 3, "small"), REG, workers=1, echo=quiet)
    big = _manifest(tmp_path, 12, "big")
    (sub, _) = submit(big, REG, dry_run=True, echo=quiet)
    assert re.search(r"^#SBATCH --time=00:10:00$", sub.text, re.M)  # 2 x one part's time, at least 10 min
    given = _manifest(tmp_path, 12, "given", {"time": "03:00:00"})
    (sub, _) = submit(given, REG, dry_run=True, echo=quiet)
    assert re.search(r"^#SBATCH --time=03:00:00$", sub.text, re.M)
