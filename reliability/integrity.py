"""Case 2, continued (issue #19): nothing is built on damaged bytes, an unreadable entry stops no
command but ``cache verify``, an entry built from bytes that changed since is reported, and a cache
moved to another root is reused as it is.

Every case works on a fresh copy of the world's entries at ``<work>/cache`` (the world was built
at another path, ``<work>/build``), through the real CLI.
"""

from __future__ import annotations

import random
import shutil

import numpy as np

from reliability.compare import comparable, differences
from reliability.record import Result, derive_seed
from reliability.world import World, cli, one_line_error


def _run(world: World, stage: str, *extra: str):
    return cli("run", stage, "-m", str(world.manifest), "--cache-root", str(world.cache), *extra)


def _cache(world: World, *args: str):
    return cli("cache", *args, "--cache-root", str(world.cache))


def meta_unreadable(world: World, base_seed: int) -> Result:
    """A damaged meta.json: verify names it; ls, plan, gc and run go on; run moves it aside and rebuilds."""
    seed = derive_seed(base_seed, "corrupt", "meta-unreadable")
    cache = world.fresh_cache()
    victim = world.entry("segment", cache).meta_path
    text = bytearray(victim.read_bytes())
    at = random.Random(seed).randrange(len(text) // 2)
    victim.write_bytes(bytes(text[:at]) + b"\x00{")  # truncated, then junk
    verify = _cache(world, "verify")
    ls = _cache(world, "ls")
    plan = cli("plan", "-m", str(world.manifest), "--cache-root", str(cache))
    gc = cli("cache", "gc", "-m", str(world.manifest), "--cache-root", str(cache), "--dry-run")
    results = cli("results", "-m", str(world.manifest), "--cache-root", str(cache))
    run = _run(world, "evaluate-depth")
    after = _cache(world, "verify")
    listed = sum(1 for ln in ls.stdout.splitlines() if ln.strip())
    ok = (verify.returncode == 1 and f"BAD {victim}" in verify.stdout and ls.returncode == 0 and listed == 7
          and "unreadable" in ls.stdout and plan.returncode == 0 and "unreadable" in plan.stdout
          and gc.returncode == 0 and results.returncode == 0 and "skipped segment" in results.stderr
          and run.returncode == 0 and "moved the entry" in run.stdout
          and after.returncode == 0 and comparable(world.entry("segment", cache)) == comparable(world.entry("segment")))
    obs = (f"verify exit {verify.returncode} ({'names it' if str(victim) in verify.stdout else 'silent'}); ls exit "
           f"{ls.returncode}, {listed} rows; plan exit {plan.returncode}; gc exit {gc.returncode}; results exit "
           f"{results.returncode}; run exit "
           f"{run.returncode}; verify after the run exit {after.returncode}; segment outputs equal the reference: "
           f"{comparable(world.entry('segment', cache)) == comparable(world.entry('segment'))}")
    return Result("corrupt-meta-unreadable", "corrupt", f"segment's meta.json truncated at byte {at} + junk; "
                  "then `cache verify`, `cache ls`, `plan`, `cache gc --dry-run`, `results`, `run evaluate-depth`, "
                  "`cache verify`", "verify exit 1 naming it; ls lists all 7 (it as unreadable); plan, gc exit 0; "
                  "results exit 0 naming it as skipped; run exit 0 moves it "
                  "aside and rebuilds it equal to the reference; verify clean", obs, ok, seed)


def flipped_input_refused(world: World, base_seed: int) -> Result:
    """Bytes flipped in a shard tar: a forced flow run refuses it; verify --repair, then run: as before."""
    seed = derive_seed(base_seed, "corrupt", "input-flip")
    rng = random.Random(seed)
    cache = world.fresh_cache(("synth", "shard"))
    shard = world.entry("shard", cache)
    tars = sorted((shard.path / "shards").glob("*.tar"))
    victim = tars[rng.randrange(len(tars))]
    data = bytearray(victim.read_bytes())
    for at in rng.sample(range(1024, len(data)), 3):
        data[at] ^= 0xFF
    victim.write_bytes(bytes(data))
    forced = _run(world, "flow", "--force")
    ok1, text = one_line_error(forced)
    repair = _cache(world, "verify", "--repair")
    rerun = _run(world, "flow")
    diff = differences(comparable(world.entry("flow")), comparable(world.entry("flow", cache)))
    ok = ok1 and str(victim) in forced.stderr and repair.returncode == 1 and rerun.returncode == 0 and not diff
    obs = (f"forced flow: {text}; verify --repair exit {repair.returncode}; rerun exit {rerun.returncode}; flow "
           f"{'equals the reference' if not diff else 'DIFFERS: ' + ', '.join(diff[:3])}")
    return Result("corrupt-input-flip", "corrupt", f"3 seeded bytes of {victim.name} flipped, then `run flow "
                  "--force`, `cache verify --repair`, `run flow`", "the forced run refuses with one line naming the "
                  "tar (exit 2); after the repair, flow equals the reference", obs, ok, seed)


def stale_downstream(world: World, base_seed: int) -> Result:
    """An input part rebuilt with other bytes: verify names the entry built from the old ones."""
    seed = derive_seed(base_seed, "corrupt", "stale-downstream")
    cache = world.fresh_cache(("synth", "shard", "flow", "segment"))
    flow = world.entry("flow", cache)
    part = sorted(flow.done_parts())[random.Random(seed).randrange(len(flow.done_parts()))]
    _rebuild_with_other_bytes(flow, part)
    verify = _cache(world, "verify")
    repair = _cache(world, "verify", "--repair")
    rerun = _run(world, "segment")
    after = _cache(world, "verify")
    named = f"segment/{world.keys['segment']} part {part}" in verify.stdout.replace(str(cache) + "/", "")
    ok = verify.returncode == 1 and named and repair.returncode == 1 and rerun.returncode == 0 and after.returncode == 0
    obs = (f"verify exit {verify.returncode} ({'names segment part ' + part if named else 'does not name it'}); "
           f"--repair exit {repair.returncode}; rerun segment exit {rerun.returncode}; verify after exit "
           f"{after.returncode}")
    return Result("corrupt-stale-downstream", "corrupt", f"flow part {part} rebuilt with other bytes (its marker "
                  "updated, as a nondeterministic rebuild leaves it), then `cache verify`, `--repair`, `run segment`",
                  "verify exit 1 naming segment part as built from changed input; repair drops it; the rerun "
                  "rebuilds it and verify is clean", obs, ok, seed)


def _rebuild_with_other_bytes(entry, part: str) -> None:
    """Rewrite one part's flow file with other values and record its new sha256 in the marker."""
    from jdof_pipe.atomic import write_json
    from jdof_pipe.cache.keys import sha256_file
    from jdof_pipe.npzio import load_npz, save_npz

    rel = f"flow/{part}.npz"
    arrays = {k: (v + np.float16(0.5)).astype(v.dtype) for k, v in load_npz(entry.file(rel)).items()}
    save_npz(entry.file(rel), arrays)
    marker = entry.marker(part)
    marker["files"][rel] = sha256_file(entry.file(rel))
    write_json(entry.marker_path(part), marker)


def relocated(world: World, base_seed: int) -> Result:
    """The world's cache copied to another root: every stage done, verify clean, entries usable there
    (a seeded choice of the stage rebuilt there: both read their inputs' recorded source paths)."""
    seed = derive_seed(base_seed, "corrupt", "relocated")
    stage = random.Random(seed).choice(("segment", "evaluate-depth"))
    target = world.folder / "moved" / "elsewhere"
    shutil.rmtree(target.parent, ignore_errors=True)
    shutil.copytree(world.base, target)
    plan = cli("plan", "-m", str(world.manifest), "--cache-root", str(target))
    verify = cli("cache", "verify", "--cache-root", str(target))
    forced = cli("run", stage, "--force", "-m", str(world.manifest), "--cache-root", str(target))
    from jdof_pipe.cache.entry import Entry

    moved = Entry(target, stage, world.keys[stage])
    diff = differences(comparable(world.entry(stage)), comparable(moved)) if moved.is_complete() else ["-"]
    states = [ln.split()[2] for ln in plan.stdout.splitlines() if ln.strip()]
    leaked = [p for p in target.rglob("*") if p.is_file() and str(world.built_at).encode() in p.read_bytes()]
    ok = (plan.returncode == 0 and set(states) == {"done"} and verify.returncode == 0 and forced.returncode == 0
          and not diff and not leaked)
    obs = (f"plan: {', '.join(sorted(set(states)))}; verify exit {verify.returncode}; {stage} rebuilt there: "
           f"exit {forced.returncode}, {'equal to the reference' if not diff else 'DIFFERS: ' + ', '.join(diff[:3])}; "
           f"files naming the old root: {[p.name for p in leaked[:3]] or 'none'}")
    shutil.rmtree(target.parent, ignore_errors=True)
    return Result("corrupt-relocated", "corrupt", "the world's cache copied to another root, then `plan`, `cache "
                  f"verify`, `run {stage} --force` there", "all done, verify clean, the rebuilt entry equals the "
                  "reference; no entry file names the root it was built at", obs, ok, seed)


def integrity_cases(world: World, base_seed: int) -> list[Result]:
    return [meta_unreadable(world, base_seed), flipped_input_refused(world, base_seed),
            stale_downstream(world, base_seed), relocated(world, base_seed)]
