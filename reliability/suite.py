"""Select and run the cases (quick or full), collect the rows, describe the machine.

A group whose own code raises still yields a (failing) row, so a suite bug never hides as a pass.
Groups run in order in one work folder; the world is built first and every group reuses it.
"""

from __future__ import annotations

import os
import platform
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from reliability import signals
from reliability.record import Result, failure
from reliability.world import ROOT, World


@dataclass(frozen=True)
class Plan:
    """How much of each group a mode runs. ``signals``: ``(stage, signal)`` pairs; the quick plan
    sends each signal once and interrupts each stage once."""

    kill_stages: tuple[str, ...]
    kills: int
    sweep: int
    concurrency: tuple[str, ...]
    limits: tuple[str, ...]
    signals: tuple[tuple[str, str], ...] = signals.ALL


QUICK = Plan(("shard", "flow", "segment", "evaluate-depth"), 1, 25, ("race-stage",),
             ("root-under-file", "root-readonly", "disk-full-fsize"), (("shard", "SIGINT"), ("segment", "SIGTERM")))
FULL = Plan(("shard", "flow", "segment", "evaluate-depth", "train"), 10, 300,
            ("race-stage", "race-part", "held-lock"),
            ("root-under-file", "root-readonly", "disk-full-fsize", "disk-full-enospc"))
GROUP_ORDER = ("kill", "corrupt", "input", "concurrency", "security")


def machine() -> str:
    import torch

    cpu = platform.processor() or platform.machine()
    return (f"{socket.gethostname()}: {platform.system()} {platform.release()} {cpu}, {os.cpu_count()} CPUs, "
            f"Python {platform.python_version()}, torch {torch.__version__}")


def commit() -> str:
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], capture_output=True, text=True, cwd=ROOT).stdout.strip()

    head = git("rev-parse", "--short", "HEAD") or "unknown"
    dirty = git("status", "--porcelain")
    return head + (" + uncommitted changes" if dirty else "")


def _groups(world: World, plan: Plan, seed: int) -> dict[str, Callable[[], list[Result]]]:
    from reliability import badinput, concurrency, corrupt, flips, hostile, integrity, kill, limits, security

    def kills() -> list[Result]:
        return (kill.kill_cases(world, seed, plan.kill_stages, plan.kills)
                + signals.signal_cases(world, seed, plan.signals))

    def corruption() -> list[Result]:
        return (corrupt.corruption_cases(world, seed) + integrity.integrity_cases(world, seed)
                + flips.sweep_cases(world, seed, plan.sweep))

    def inputs() -> list[Result]:
        rows = badinput.bad_input_cases(world, world.folder, seed) + hostile.hostile_cases(world, world.folder, seed)
        mountable = limits.can_mount()
        by_name = {"root-under-file": lambda: limits.root_under_file(world),
                   "root-readonly": lambda: limits.root_readonly(world, mountable),
                   "disk-full-fsize": lambda: limits.disk_full_fsize(world),
                   "disk-full-enospc": lambda: limits.disk_full_enospc(world, mountable)}
        return rows + [by_name[n]() for n in plan.limits]

    def conc() -> list[Result]:
        by_name = {"race-stage": concurrency.race_stage, "race-part": concurrency.race_part,
                   "held-lock": concurrency.held_lock}
        return [by_name[n](world) for n in plan.concurrency]

    return {"kill": kills, "corrupt": corruption, "input": inputs, "concurrency": conc,
            "security": lambda: security.security_cases(world)}


def run_suite(plan: Plan, work: Path, seed: int, groups: tuple[str, ...] = GROUP_ORDER,
              echo: Callable[[str], None] = print) -> tuple[list[Result], dict[str, float]]:
    """Build the world under ``work`` and run ``groups``; ``(rows, seconds per group)``."""
    work.mkdir(parents=True, exist_ok=True)
    world = World(work)
    t0 = time.perf_counter()
    built = world.build()
    rows, seconds = [built], {"kill": time.perf_counter() - t0}
    echo(f"[{built.status}] {built.case} ({seconds['kill']:.0f} s)")
    if not built.passed:
        return rows, seconds
    for name, fn in _groups(world, plan, seed).items():
        if name not in groups:
            continue
        t0 = time.perf_counter()
        try:
            got = fn()
        except Exception as exc:  # noqa: BLE001 - a suite bug becomes a failing row
            got = [failure(f"{name}-suite", name, f"the {name} group", "every case runs", exc)]
        seconds[name] = seconds.get(name, 0.0) + time.perf_counter() - t0
        for r in got:
            echo(f"[{r.status}] {r.case}")
        rows += got
    return rows, seconds
