"""Case 1, continued: SIGINT (Ctrl-C: the terminal signals the whole process group) and SIGTERM
(``kill PID``, ``scancel``, SLURM's time limit: here sent to the main process only, so the pool's
workers must be stopped by it) at a seeded instant of ``run STAGE --workers 2``, then a rerun.

Pass: exit 130 / 143, one stderr line ``interrupted (SIG...): rerun the same command to resume ...``
and no traceback, the invariant at every poll, no worker left alive, then the rerun exits 0 with
outputs equal to the reference and nothing left in ``.staging``.
"""

from __future__ import annotations

import signal
import time

from reliability.compare import comparable, differences
from reliability.kill import StageKills, run_watched
from reliability.record import Result, derive_seed
from reliability.world import World

CASES = {"SIGINT": (signal.SIGINT, True), "SIGTERM": (signal.SIGTERM, False)}   # name: (signal, to the group)
ALL = tuple((stage, name) for stage in ("shard", "segment") for name in CASES)


def _stderr_lines(err: str) -> list[str]:
    """stderr's lines (tqdm does not draw to a pipe: ``disable=None``)."""
    return [ln for ln in err.splitlines() if ln.strip()]


def signal_case(world: World, stage: str, sig: int, group: bool, base_seed: int) -> Result:
    name = signal.Signals(sig).name
    sk = StageKills(world, stage, base_seed)
    seed = derive_seed(base_seed, "kill", f"{name}-{stage}")
    at = sk.draw(seed)
    world.fresh_cache(sk.upstream)
    t0 = time.perf_counter()
    res, poll1 = run_watched(sk._args(2), sk._entry().path, kill=at, sig=sig, group=group)
    lines = _stderr_lines(res["err"])
    code = 128 + sig
    said = bool(lines) and lines[-1].startswith(f"interrupted ({name}): rerun the same command to resume")
    clean = res["rc"] == code and said and "Traceback" not in res["err"]
    interrupted = res["killed"] and not sk._entry().is_complete()
    res2, poll2 = run_watched(sk._args(2), sk._entry().path)
    entry = sk._entry()
    diff = differences(sk.ref, comparable(entry)) if entry.is_complete() else ["(incomplete)"]
    staging = entry.path / ".staging"
    left = sorted(p.name for p in staging.iterdir()) if staging.is_dir() else []
    ok = (not interrupted or clean) and res2["rc"] == 0 and not diff and not left and not entry.verify() \
        and not poll1.problems and not poll2.problems
    obs = (f"{'interrupted' if interrupted else 'completed before the signal'}: exit {res['rc']}, "
           f"last stderr line {lines[-1][:120] if lines else '(none)'!r}; traceback: {'Traceback' in res['err']}; "
           f"rerun exit {res2['rc']}, outputs {'identical' if not diff else 'DIFFER: ' + ', '.join(diff[:3])}; "
           f"staging left: {len(left)}; violations: {poll1.problems + poll2.problems or 'none'}")
    target = "its process group" if group else "the main process only"
    return Result(f"{name.lower()}-{stage}", "kill", f"{name} to {target} of `run {stage} --workers 2` "
                  f"{at[1] * 1000:.0f} ms into phase {at[0]}, then rerun",
                  f"exit {code}, one `interrupted ({name}): rerun the same command to resume` line, no traceback; "
                  "rerun exit 0, outputs equal the reference", obs, ok, seed, time.perf_counter() - t0)


def signal_cases(world: World, base_seed: int, which: tuple[tuple[str, str], ...] = ALL) -> list[Result]:
    """One case per ``(stage, signal name)`` of ``which``."""
    return [signal_case(world, stage, *CASES[name], base_seed) for stage, name in which]
