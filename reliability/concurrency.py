"""Case 4: concurrent runs of the same stage and part (the per-part flock of ``jdof_pipe.cache.lock``).

* ``race-stage``: two ``run shard`` processes started together on one cache: every part is built
  exactly once in all (the ``built N`` counts add up to the part count), one valid entry results;
* ``race-part``: two ``run shard --shard-index 0 --num-shards 4`` processes (the same single part):
  one builds it, the other waits on the lock and finds it done; a full ``run`` then completes;

In both races the suite holds part 000000's lock until both processes have been running a while
(the other parts done, or 2 s past the entry's creation), so that they are certainly both inside
the part phase at once (process start-up jitter would otherwise let one finish first);
* ``held-lock``: the suite holds part 000000's lock (as a slow builder would) while the CLI runs:
  the CLI must not touch the part while it waits, then builds it once the lock is free.

A poller checks the cache invariant throughout; the final entry must verify and equal the reference.
"""

from __future__ import annotations

import re
import time

from reliability.compare import comparable, differences
from reliability.record import Result
from reliability.watch import Poller
from reliability.world import World, cli, popen


def _built(out: str) -> int:
    """Parts this ``run`` built, from its report line (``complete (nothing to do)``: none)."""
    m = re.search(r"shard \w+: built (\d+)", out)
    if m:
        return int(m.group(1))
    return 0 if re.search(r"shard \w+: complete \(nothing to do\)", out) else -1


def _final_check(world: World) -> tuple[bool, str]:
    entry = world.entry("shard", world.cache)
    if not entry.is_complete():
        return False, "entry not complete"
    diff = differences(comparable(world.entry("shard")), comparable(entry))
    bad = entry.verify()
    return not diff and not bad, f"verify: {len(bad)} bad; outputs {'equal the reference' if not diff else 'DIFFER'}"


def _pair(world: World, extra: list[str], others: int) -> tuple[list[tuple[int, str, str]], Poller, bool]:
    """Two identical ``run shard`` processes with part 000000's lock held until ``others`` other parts
    are done (and 2 s have passed since the entry appeared); returns runs, poller, both-were-waiting."""
    args = ["run", "shard", "-m", str(world.manifest), "--cache-root", str(world.cache), "--workers", "1", *extra]
    entry = world.entry("shard", world.cache)
    with Poller(entry.path) as poll:
        with entry.lock("000000"):
            procs = [popen(*args) for _ in range(2)]
            t_meta = None
            while all(p.poll() is None for p in procs) and time.perf_counter() < (t_meta or 1e18) + 60:
                if t_meta is None and entry.meta_path.exists():
                    t_meta = time.perf_counter()
                if t_meta and time.perf_counter() > t_meta + 2 and len(entry.done_parts()) >= others:
                    break
                time.sleep(0.01)
            both_waiting = all(p.poll() is None for p in procs)
        outs = [p.communicate(timeout=300) for p in procs]
    return [(p.returncode, o, e) for p, (o, e) in zip(procs, outs)], poll, both_waiting


def race_stage(world: World) -> Result:
    t0 = time.perf_counter()
    world.fresh_cache(("synth",))
    n = len(world.entry("shard").parts())
    runs, poll, both = _pair(world, [], n - 1)
    built = [_built(o) for _, o, _ in runs]
    fine, text = _final_check(world)
    ok = both and all(rc == 0 for rc, _, _ in runs) and sum(built) == n and fine and not poll.problems
    obs = (f"both running when part 000000's lock was released: {both}; exit codes {[rc for rc, _, _ in runs]}; "
           f"parts built {built} (sum {sum(built)} of {n}); {poll.checks} polls, violations: "
           f"{poll.problems or 'none'}; {text}")
    return Result("concurrency-race-stage", "concurrency", "two `run shard` processes started together on one cache",
                  "both exit 0; each part built once in all; one valid entry equal to the reference", obs, ok, None,
                  time.perf_counter() - t0)


def race_part(world: World) -> Result:
    t0 = time.perf_counter()
    world.fresh_cache(("synth",))
    runs, poll, both = _pair(world, ["--shard-index", "0", "--num-shards", "4"], 0)
    built = [_built(o) for _, o, _ in runs]
    rest = cli("run", "shard", "-m", str(world.manifest), "--cache-root", str(world.cache), "--workers", "1")
    fine, text = _final_check(world)
    ok = (both and all(rc == 0 for rc, _, _ in runs) and sorted(built) == [0, 1] and rest.returncode == 0
          and "built 3, already done 1" in rest.stdout and fine and not poll.problems)
    obs = (f"both waiting when the lock was released: {both}; exit codes {[rc for rc, _, _ in runs]}; "
           f"part 000000 built by {built.count(1)} process(es) {built}; "
           f"{poll.checks} polls, violations: {poll.problems or 'none'}; the full run then built "
           f"{_built(rest.stdout)} parts; {text}")
    return Result("concurrency-race-part", "concurrency",
                  "two `run shard --shard-index 0 --num-shards 4` processes (the same part) started together",
                  "one builds part 000000, the other waits and finds it done; no corruption", obs, ok, None,
                  time.perf_counter() - t0)


def held_lock(world: World, hold_after_start: float = 2.0) -> Result:
    """Hold part 000000's lock until the CLI has been waiting ``hold_after_start`` s past its entry's creation."""
    t0 = time.perf_counter()
    world.fresh_cache(("synth",))
    entry = world.entry("shard", world.cache)
    staged_while_held = False
    with entry.lock("000000") as lock:
        assert lock.acquired
        proc = popen("run", "shard", "-m", str(world.manifest), "--cache-root", str(world.cache), "--workers", "1",
                     "--shard-index", "0", "--num-shards", "4")
        deadline = None
        while proc.poll() is None and (deadline is None or time.perf_counter() < deadline):
            if deadline is None and entry.meta_path.exists():
                deadline = time.perf_counter() + hold_after_start
            staging = entry.path / ".staging"
            if entry.marker("000000") is not None or (staging.is_dir() and any(staging.glob("000000.*"))):
                staged_while_held = True
            time.sleep(0.01)
        waiting = proc.poll() is None
    out, err = proc.communicate(timeout=300)
    built = _built(out)
    ok = (waiting and not staged_while_held and proc.returncode == 0 and built == 1
          and entry.marker("000000") is not None)
    obs = (f"CLI still waiting when the lock was released: {waiting}; part touched while the lock was held: "
           f"{staged_while_held}; then exit {proc.returncode}, built {built}")
    if proc.returncode:
        obs += f"; stderr: {err.strip()[-300:]}"
    return Result("concurrency-held-lock", "concurrency",
                  f"the suite holds part 000000's flock while `run shard --shard-index 0 --num-shards 4` runs "
                  f"(released {hold_after_start:.0f} s after the entry appeared)",
                  "the CLI waits without touching the part, then builds it", obs, ok, None, time.perf_counter() - t0)


def concurrency_cases(world: World) -> list[Result]:
    return [race_stage(world), race_part(world), held_lock(world)]
