"""The spine through the real CLI and the real synth stage: kill -9 and resume, disjoint shards,
no-op reruns, plan states, cache verify / gc, and one-line errors with exit code 2."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from jdof_pipe.cache.entry import Entry

TINY = ("seed: 7\ndeterministic: true\nworkers: 1\ndatasets:\n  synthetic: {format: synth}\nstages:\n  synth:\n"
        "    params: {width: 128, height: 48, drives: %d, frames_per_drive: %d, flow2015_pairs: 0,"
        " cityscapes_sequences: 0, test_drives: 1}\n")


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "jdof_pipe.cli.main", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


def _manifest(tmp_path: Path, drives: int = 4, frames: int = 6, name: str = "m.yaml") -> Path:
    p = tmp_path / name
    p.write_text(TINY % (drives, frames))
    return p


def _entry(cache: Path) -> Entry:
    (key_dir,) = (cache / "synth").iterdir()
    return Entry(cache, "synth", key_dir.name)


def test_help_lists_commands() -> None:
    res = _cli("--help")
    assert res.returncode == 0
    for cmd in ("validate", "plan", "run", "cache", "stages", "submit", "status", "predict"):
        assert f"  {cmd} " in res.stdout


def test_misspelt_stage_param_exit_2(tmp_path: Path) -> None:
    p = tmp_path / "m.yaml"
    p.write_text("stages:\n  synth:\n    params:\n      widht: 128\n")
    res = _cli("validate", str(p))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.startswith(f"error: {p}:4: stages.synth.params.widht: unknown key (expected one of: width,")


def test_kill_9_then_rerun_builds_only_missing_parts(tmp_path: Path) -> None:
    man = _manifest(tmp_path, drives=6, frames=10)
    cache = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "jdof_pipe.cli.main", "run", "synth", "-m", str(man),
                             "--cache-root", str(cache), "--workers", "1"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline:
        parts = cache / "synth"
        if parts.is_dir() and any(parts.glob("*/parts/drive_*.json")):
            break
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    entry = _entry(cache)
    done = entry.done_parts()
    total = entry.parts()
    assert 0 < len(done) < len(total), (done, total)
    assert not entry.is_complete()
    before = {p: entry.marker(p)["created"] for p in done}

    res = _cli("run", "synth", "-m", str(man), "--cache-root", str(cache), "--workers", "1")
    assert res.returncode == 0, res.stderr
    assert f"already done {len(done)}" in res.stdout and f"built {len(total) - len(done)}" in res.stdout
    assert {p: entry.marker(p)["created"] for p in done} == before  # completed parts were not rebuilt
    assert entry.is_complete() and entry.verify() == []
    assert not any((entry.path / ".staging").iterdir())

    clean = tmp_path / "clean"
    assert _cli("run", "synth", "-m", str(man), "--cache-root", str(clean)).returncode == 0
    assert _entry(clean).files() == entry.files()  # byte-identical to an uninterrupted run


def test_disjoint_shard_processes_equal_single_run(tmp_path: Path) -> None:
    man = _manifest(tmp_path)
    base = [sys.executable, "-m", "jdof_pipe.cli.main", "run", "synth", "-m", str(man), "--num-shards", "2"]
    procs = [subprocess.Popen(base + ["--shard-index", str(i), "--cache-root", str(tmp_path / "sharded")],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in (0, 1)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    assert _cli("run", "synth", "-m", str(man), "--cache-root", str(tmp_path / "single")).returncode == 0
    a, b = _entry(tmp_path / "sharded"), _entry(tmp_path / "single")
    assert a.key == b.key and a.is_complete() and b.is_complete()
    assert a.files() == b.files()


def test_noop_rerun_plan_verify_gc(tmp_path: Path) -> None:
    man = _manifest(tmp_path, drives=2, frames=4)
    cache = tmp_path / "c"
    assert _cli("plan", "-m", str(man), "--cache-root", str(cache), "--json").returncode == 0
    plan = json.loads(_cli("plan", "-m", str(man), "--cache-root", str(cache), "--json").stdout)
    assert [s["state"] for s in plan["stages"]] == ["missing"]
    assert _cli("run", "synth", "-m", str(man), "--cache-root", str(cache)).returncode == 0
    t0 = time.perf_counter()
    res = _cli("run", "synth", "-m", str(man), "--cache-root", str(cache))
    elapsed = time.perf_counter() - t0
    assert res.returncode == 0 and "complete (nothing to do)" in res.stdout
    assert elapsed < 2.0, f"no-op rerun took {elapsed:.2f} s"
    plan = json.loads(_cli("plan", "-m", str(man), "--cache-root", str(cache), "--json").stdout)
    assert plan["stages"][0]["state"] == "done"

    # another manifest's entry in the cache: this one has never built the stage, so it is missing
    man2 = _manifest(tmp_path, drives=2, frames=5, name="m2.yaml")
    plan2 = json.loads(_cli("plan", "-m", str(man2), "--cache-root", str(cache), "--json").stdout)
    assert plan2["stages"][0]["state"] == "missing" and plan2["stages"][0]["key"] != plan["stages"][0]["key"]
    # a changed param in the same manifest file: its old entry is stale, gc removes it once the
    # new one is the manifest's
    man.write_text(man2.read_text())
    plan2 = json.loads(_cli("plan", "-m", str(man), "--cache-root", str(cache), "--json").stdout)
    assert plan2["stages"][0]["state"] == "stale" and plan2["stages"][0]["key"] != plan["stages"][0]["key"]
    res = _cli("cache", "gc", "-m", str(man2), "--cache-root", str(cache), "--dry-run")
    assert f"would remove synth/{plan['stages'][0]['key']}" in res.stdout
    assert (cache / "synth" / plan["stages"][0]["key"]).is_dir()

    entry = _entry(cache)
    assert _cli("cache", "verify", "--cache-root", str(cache)).returncode == 0
    victim = entry.file(sorted(entry.files())[3])
    victim.write_bytes(victim.read_bytes()[:-1] + bytes([victim.read_bytes()[-1] ^ 1]))
    res = _cli("cache", "verify", "--cache-root", str(cache))
    assert res.returncode == 1 and f"BAD {victim}: checksum mismatch" in res.stdout

    res = _cli("cache", "gc", "-m", str(man2), "--cache-root", str(cache))
    assert res.returncode == 0 and not (cache / "synth" / plan["stages"][0]["key"]).exists()
    ls = json.loads(_cli("cache", "ls", "--cache-root", str(cache), "--json").stdout)
    assert ls == []


@pytest.mark.parametrize("args, needle", [
    (["run", "nosuchstage", "-m", "{m}"], "unknown stage 'nosuchstage'"),
    (["run", "synth", "-m", "{m}", "--shard-index", "3", "--num-shards", "2"], "--shard-index must be in [0, 2)"),
    (["cache", "show", "synth/../../etc", "--cache-root", "{t}"], "expected STAGE/KEY"),
    (["validate", "{t}/missing.yaml"], "manifest not found"),
])
def test_user_errors_are_one_line(tmp_path: Path, args: list[str], needle: str) -> None:
    man = _manifest(tmp_path)
    res = _cli(*[a.format(m=man, t=tmp_path) for a in args])
    assert res.returncode == 2, res
    assert needle in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
