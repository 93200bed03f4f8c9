"""Case 1: ``kill -9`` at seeded random instants during ``jdof-pipe run STAGE``, then a rerun.

The reference of a stage is its entry from the world's uninterrupted CLI run (for ``train``, a run
of its own with real steps: the world trains zero epochs); its poller's timeline (when each part
marker appeared, when the entry completed, from the first part being staged) gives the stage's
phases. A kill's seed draws a phase ``k`` in ``0..n`` (n parts; phase k lies between the k-th
marker and the next one, phase n is the finalize step) and an instant uniform within it: the run is
SIGKILLed (its whole session, pool workers included) that long after its own k-th marker appeared
(k = 0: after its first part was staged), whatever its start-up took. A draw that lands after the
entry completed is not a kill: that run's own (cold) timeline replaces the reference's and the next
seed is drawn. A poller checks the cache invariant (:mod:`reliability.watch`) during both runs.

Pass: no violation at any poll, the rerun exits 0, parts complete before the kill are kept as they
were (marker bytes unchanged), the entry verifies, nothing is left in ``.staging`` and the outputs
equal the reference's (:mod:`reliability.compare`).
"""

from __future__ import annotations

import os
import random
import signal
import time
from pathlib import Path

from reliability.compare import comparable, differences
from reliability.record import Result, derive_seed
from reliability.watch import Poller, cache_problems, work_started
from reliability.world import STAGES, World, manifest_body, popen, resolve_keys, write_manifest

# a train run with real steps, a work checkpoint after each and a mask refresh before epoch 1
TRAIN_KILL = {"epochs": 2, "max_steps_per_epoch": 3, "refresh_every": 1}


def _markers(entry_dir: Path) -> int:
    parts = entry_dir / "parts"
    return sum(1 for m in parts.glob("*.json") if m.stem != "_final") if parts.is_dir() else 0


def run_watched(args: list[str], entry_dir: Path, kill: tuple[int, float] | None = None,
                sig: int = signal.SIGKILL, group: bool = True) -> tuple[dict, Poller]:
    """Run the CLI while polling ``entry_dir``; with ``kill = (k, delay)`` send ``sig`` to its session
    (``group``; else to the main process only) ``delay`` s after the k-th part marker appeared
    (k = 0: the first part was staged)."""
    t0 = time.perf_counter()
    with Poller(entry_dir) as poll:
        proc = popen(*args)
        killed = False
        if kill is not None:
            k, delay = kill
            start = None
            while proc.poll() is None and (start is None or time.perf_counter() - start < delay):
                if start is None and (_markers(entry_dir) >= k if k else work_started(entry_dir)):
                    start = time.perf_counter()
                time.sleep(0.002)
            if proc.poll() is None:
                (os.killpg if group else os.kill)(proc.pid, sig)
                killed = True
        out, err = proc.communicate(timeout=600)
    return {"rc": proc.returncode, "out": out, "err": err, "killed": killed,
            "seconds": time.perf_counter() - t0}, poll


class StageKills:
    """The kill trials of one stage of :data:`reliability.world.STAGES`."""

    def __init__(self, world: World, stage: str, base_seed: int) -> None:
        self.world, self.stage, self.base_seed = world, stage, base_seed
        self.manifest = world.manifest
        if stage == "train":
            self.manifest = write_manifest(world.folder / "train-kill.yaml", manifest_body(**TRAIN_KILL))
        self.key = resolve_keys(self.manifest, world.cache)[stage]
        self.upstream = STAGES[:STAGES.index(stage)]
        self.ref: dict[str, str] = {}
        self.ref_raw: dict[str, str] = {}
        self.timeline: list[float] = []
        if stage != "train":
            self.ref = comparable(world.entry(stage))
            self.ref_raw = dict(world.entry(stage).files())
            self.timeline = world.timelines[stage]

    def _entry(self):
        from jdof_pipe.cache.entry import Entry

        return Entry(self.world.cache, self.stage, self.key)

    def _args(self, workers: int) -> list[str]:
        return ["run", self.stage, "-m", str(self.manifest), "--cache-root", str(self.world.cache),
                "--workers", str(workers)]

    def reference(self) -> Result:
        """The train stage's own uninterrupted run (the world's train is zero epochs)."""
        self.world.fresh_cache(self.upstream)
        res, poll = run_watched(self._args(1), self._entry().path)
        entry = self._entry()
        self.ref = comparable(entry) if entry.is_complete() else {}
        self.ref_raw = dict(entry.files())
        self.timeline = poll.timeline() or []
        ok = res["rc"] == 0 and not poll.problems and bool(self.ref) and not entry.verify() and bool(self.timeline)
        phase = self.timeline[-1] if self.timeline else 0.0
        obs = (f"exit {res['rc']}; part phase {phase:.1f} s; {len(self.ref)} files; "
               f"{poll.checks} invariant checks, violations: {poll.problems or 'none'}")
        return Result(f"kill-{self.stage}-ref", "kill", f"uninterrupted `run {self.stage}` "
                      f"({TRAIN_KILL}, the reference)", "exit 0, complete entry, invariant at every poll", obs, ok,
                      None, res["seconds"])

    def draw(self, seed: int) -> tuple[int, float]:
        """``(k, delay)``: phase k (uniform over 0..n) and an instant uniform within its duration."""
        rng = random.Random(seed)
        n = len(self.timeline) - 1
        k = rng.randint(0, n)
        begin = 0.0 if k == 0 else self.timeline[k - 1]
        return k, rng.uniform(0.0, max(0.005, self.timeline[k] - begin))

    def trial(self, i: int, max_draws: int = 5) -> Result:
        """Kill ``i``: redraws (next seed) when the entry completed before the drawn instant."""
        workers = 2 if i % 2 else 1  # odd kills run a process pool (forkserver workers die too)
        seed = 0
        for draw in range(max_draws):
            seed = derive_seed(self.base_seed, "kill", self.stage, i, draw)
            at = self.draw(seed)
            self.world.fresh_cache(self.upstream)
            t0 = time.perf_counter()
            killed, poll1 = run_watched(self._args(workers), self._entry().path, kill=at)
            if killed["killed"] and not self._entry().is_complete():
                return self._rerun(i, seed, at, workers, poll1, t0, draw)
            self.timeline = poll1.timeline() or self.timeline  # this run's own (cold) phases
        return Result(f"kill-{self.stage}-{i}", "kill", f"SIGKILL `run {self.stage}`", "a kill mid-run",
                      f"the entry was complete before each of {max_draws} drawn instants", False, seed)

    def _rerun(self, i: int, seed: int, at: tuple[int, float], workers: int, poll1: Poller, t0: float,
               draw: int) -> Result:
        entry = self._entry()
        done = sorted(entry.done_parts()) if entry.path.exists() else []
        total = len(entry.parts()) if entry.meta() else 0
        before = {p: entry.marker_path(p).read_bytes() for p in done}
        resumable = (entry.path / "work" / "last.pt").is_file()  # train: a work checkpoint to resume from
        others = cache_problems(self.world.cache)  # every entry in the cache, not just this one
        res, poll2 = run_watched(self._args(workers), entry.path)
        others += cache_problems(self.world.cache)
        kept = all(entry.marker_path(p).is_file() and entry.marker_path(p).read_bytes() == b for p, b in before.items())
        complete = entry.is_complete()
        diff = differences(self.ref, comparable(entry)) if complete else ["(incomplete)"]
        bad = entry.verify() if complete else []
        staging = entry.path / ".staging"
        leftovers = sorted(p.name for p in staging.iterdir()) if staging.is_dir() else []
        ok = (res["rc"] == 0 and complete and not diff and not bad and kept and not leftovers
              and not poll1.problems and not poll2.problems and not others)
        obs = (f"killed with {len(done)}/{total or '?'} parts done ({poll1.checks} polls, violations: "
               f"{poll1.problems or 'none'}); rerun exit {res['rc']} ({poll2.checks} polls, violations: "
               f"{poll2.problems or 'none'}); done parts kept: {kept}; outputs "
               f"{'identical' if not diff else 'DIFFER: ' + ', '.join(diff[:4])} ({len(self.ref)} files); "
               f"verify: {len(bad)} bad; staging left: {len(leftovers)}; other entries after kill and rerun: "
               f"{others or 'fine'}")
        if self.stage == "train":
            obs += f"; work checkpoint to resume from: {resumable}"
        raw = [r for r in differences(self.ref_raw, dict(entry.files())) if r not in diff] if complete else []
        if raw:  # train only: equal once normalised (see reliability.compare)
            obs += f"; bytes differ only in normalised fields (timings, saved RNG state) of: {', '.join(raw)}"
        if res["rc"] != 0:
            obs += f"; rerun stderr: {res['err'].strip()[-300:]}"
        n = len(self.timeline) - 1
        anchor = f"part marker {at[0]} of {n} appeared" if at[0] else "its first part was staged"
        action = (f"SIGKILL `run {self.stage} --workers {workers}` {at[1] * 1000:.0f} ms after {anchor} "
                  f"(phase {at[0]} of 0..{n}{', draw ' + str(draw + 1) if draw else ''}), then rerun")
        expected = "invariant at every poll; rerun exit 0 keeps done parts; outputs equal the reference"
        return Result(f"kill-{self.stage}-{i}", "kill", action, expected, obs, ok, seed, time.perf_counter() - t0,
                      {"parts_done_at_kill": len(done), "parts": total, "phase": at[0], "delay_s": at[1],
                       "draws": draw + 1})


def kill_cases(world: World, base_seed: int, stages: tuple[str, ...], kills: int) -> list[Result]:
    """``kills`` kill rows per stage (plus the train stage's own reference row)."""
    rows: list[Result] = []
    for stage in stages:
        sk = StageKills(world, stage, base_seed)
        if stage == "train":
            rows.append(sk.reference())
            if not rows[-1].passed:
                continue
        rows += [sk.trial(i) for i in range(kills)]
    return rows
