"""The suite's tiny synthetic world, its manifests and a runner for the real CLI.

The base world is built once, by one uninterrupted ``jdof-pipe run evaluate-depth`` (the reference
run of every stage): synth (128x48, 3 drives x 6 frames, 2 Flow-2015 pairs), shard (2 triplets per
tar: 4 parts), flow (DIS), segment, a zero-epoch train (the nets at init: evaluate-depth only needs
a checkpoint), export-gt (2 parts) and evaluate-depth. It is built at ``<work>/build`` and moved to
``<work>/base``; a case gets a fresh copy of the entries it needs at ``<work>/cache``. So every case
also checks that entries work, and compare equal, at a cache root other than the one they were
built at (no entry records its cache root: paths are relative to the dataset root).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import yaml

if TYPE_CHECKING:  # pragma: no cover
    from reliability.record import Result

ROOT = Path(__file__).resolve().parents[1]
SYNTH = {"width": 128, "height": 48, "drives": 3, "frames_per_drive": 6, "flow2015_pairs": 2,
         "cityscapes_sequences": 0, "test_drives": 1}
MODELS = {"preset": "demo", "depth": {"widths": [4, 8, 8, 8, 8]}, "flow": {"widths": [4, 8, 8, 8, 8]},
          "pose": {"widths": [4, 4, 8, 8, 8], "head_width": 8}}
TRAIN = {"epochs": 0, "batch_size": 2, "refresh_every": 0, "checkpoint_every": 1, "num_workers": 0,
         "device": "cpu", "models": MODELS}
STAGES = ("synth", "shard", "flow", "segment", "train", "export-gt", "evaluate-depth")


def stages_body(**train: Any) -> dict[str, Any]:
    """The ``stages:`` mapping of the world; ``train`` overrides the train stage's params."""
    return {
        "synth": {"params": dict(SYNTH)},
        "shard": {"params": {"width": 128, "height": 48, "samples_per_shard": 2}},
        "flow": {"params": {"batch_size": 4}},
        "segment": {"params": {"min_area": 0}},
        "train": {"params": {**TRAIN, **train}},
        "export-gt": {"params": {"protocol": "eigen", "frames_per_part": 2}},
        "evaluate-depth": {"params": {"samples": 1}},
    }


def manifest_body(**train: Any) -> dict[str, Any]:
    return {"name": "reliability", "seed": 7, "deterministic": True, "workers": 1,
            "datasets": {"synthetic": {"format": "synth"}}, "stages": stages_body(**train)}


def write_manifest(path: Path, body: dict[str, Any]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(body, sort_keys=False))
    return path


def cli_env() -> dict[str, str]:
    """The CLI's environment: one thread per process (the machine is small and shared)."""
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    for var in ("JDOF_CACHE", "SLURM_ARRAY_TASK_ID", "SLURM_ARRAY_TASK_COUNT", "RANK", "WORLD_SIZE",
                "OPENCV_LOG_LEVEL"):  # the CLI must keep stderr to one line by itself
        env.pop(var, None)
    return env


def cli_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "jdof_pipe.cli.main", *args]


def cli(*args: str, timeout: float = 300, preexec_fn: Callable[[], None] | None = None,
        cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``jdof-pipe ARGS`` in a fresh interpreter and capture its output."""
    return subprocess.run(cli_argv(*args), capture_output=True, text=True, timeout=timeout, env=cli_env(),
                          preexec_fn=preexec_fn, cwd=cwd or ROOT)


def popen(*args: str) -> subprocess.Popen[str]:
    """Start ``jdof-pipe ARGS`` in its own session (so a kill reaches any pool workers too)."""
    return subprocess.Popen(cli_argv(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=cli_env(), cwd=ROOT, start_new_session=True)


def one_line_error(res: subprocess.CompletedProcess[str], code: int = 2) -> tuple[bool, str]:
    """``(ok, text)``: exit ``code``, exactly one stderr line starting ``error:``, no traceback."""
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    ok = res.returncode == code and len(lines) == 1 and lines[0].startswith("error:") and "Traceback" not in res.stderr
    first = lines[0] if lines else "(no stderr)"
    text = f"exit {res.returncode}, {len(lines)} stderr line(s): {first[:400]}"
    return ok, text


def resolve_keys(manifest: Path, cache: Path) -> dict[str, str]:
    """``{stage: cache key}`` of every stage ``manifest`` resolves to."""
    from jdof_pipe.manifest import load_manifest
    from jdof_pipe.registry import Registry
    from jdof_pipe.resolve import resolve

    reg = Registry.from_entry_points()
    return {name: node.key for name, node in resolve(load_manifest(manifest, reg, cache), reg).items()}


class World:
    """The base world under ``folder``: ``manifest`` (zero-epoch train), ``base`` (the built entries),
    ``cache`` (the one live cache path cases work in) and each stage's key."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.manifest = write_manifest(folder / "m.yaml", manifest_body())
        self.base = folder / "base"
        self.built_at = folder / "build"
        self.cache = folder / "cache"
        self.keys: dict[str, str] = resolve_keys(self.manifest, self.cache)
        self.timelines: dict[str, list[float]] = {}  # per stage: Poller.timeline() of the reference run

    def build(self) -> "Result":
        """The reference run of every stage through the CLI, watched; returns its table row."""
        from reliability.record import Result
        from reliability.watch import Poller

        shutil.rmtree(self.built_at, ignore_errors=True)
        shutil.rmtree(self.base, ignore_errors=True)
        polls = {s: Poller(self.built_at / s / self.keys[s]) for s in STAGES}
        t0 = time.perf_counter()
        with contextlib.ExitStack() as stack:
            for p in polls.values():
                stack.enter_context(p)
            res = cli("run", "evaluate-depth", "-m", str(self.manifest), "--cache-root", str(self.built_at),
                      "--workers", "1")
        seconds = time.perf_counter() - t0
        for s, p in polls.items():
            self.timelines[s] = p.timeline() or []
        problems = [f"{s}: {p.problems}" for s, p in polls.items() if p.problems]
        complete = all(self.entry(s, self.built_at).is_complete() for s in STAGES)
        if complete:
            self.built_at.rename(self.base)
        checks = sum(p.checks for p in polls.values())
        ok = res.returncode == 0 and complete and not problems
        obs = (f"exit {res.returncode} in {seconds:.1f} s, every entry complete: {complete}; {checks} invariant "
               f"checks over the 7 entries, violations: {problems or 'none'}")
        if res.returncode:
            obs += f"; stderr: {res.stderr.strip()[-300:]}"
        return Result("world", "kill", f"uninterrupted `run evaluate-depth` of the tiny world ({', '.join(STAGES)}): "
                      "the reference run of every stage", "exit 0, every entry complete, invariant at every poll",
                      obs, ok, None, seconds)

    def entry(self, stage: str, cache: Path | None = None):
        from jdof_pipe.cache.entry import Entry

        return Entry(cache or self.base, stage, self.keys[stage])

    def fresh_cache(self, only: tuple[str, ...] | None = None) -> Path:
        """``<work>/cache`` emptied and refilled with copies of the base entries of ``only`` (default all)."""
        shutil.rmtree(self.cache, ignore_errors=True)
        self.cache.mkdir(parents=True)
        for stage in STAGES if only is None else only:
            src = self.base / stage / self.keys[stage]
            shutil.copytree(src, self.cache / stage / self.keys[stage],
                            ignore=shutil.ignore_patterns(".locks", ".staging"))
        return self.cache

    def kitti_root(self, dst: Path) -> Path:
        """The synth entry's files as a plain KITTI-raw folder (cases may damage it)."""
        src = self.base / "synth" / self.keys["synth"]
        shutil.rmtree(dst, ignore_errors=True)
        shutil.copytree(src, dst, ignore=shutil.ignore_patterns("parts", "meta.json", ".locks", ".staging"))
        return dst
