"""Case 2: corruption of a committed cache file, then detection, a clear reader error and repair.

For each target (a truncated tar shard, a flipped byte in a flow npz, in an export-gt index
Parquet and in the train checkpoint), on a fresh copy of the world's cache, at a seeded offset:

1. ``jdof-pipe cache verify`` exits 1 and names exactly that file (``BAD <path>: checksum mismatch``);
2. the library reader raises one UserError naming the file (:mod:`reliability.readers`);
3. the downstream stage, run through the CLI, exits 2 with one line naming the file;
4. ``cache verify --repair`` forgets exactly the damaged part, ``run`` rebuilds only it (``built 1``)
   and the finalize step, every other part's marker is byte-for-byte untouched, and the entry's
   outputs equal the undamaged reference again.
"""

from __future__ import annotations

import random
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from reliability.compare import comparable, differences
from reliability.readers import Reader, probe, read_checkpoint, read_gt_index, read_npz, read_tar
from reliability.record import Result, derive_seed
from reliability.world import STAGES, World, cli, one_line_error


@dataclass(frozen=True)
class Target:
    fmt: str
    stage: str
    rel: str
    damage: str  # "truncate" or "flip"
    downstream: str
    reader: Reader
    reader_name: str


TARGETS = (
    Target("tar", "shard", "shards/000001.tar", "truncate", "flow", read_tar, "jdof_pipe.data.decode.index_shard"),
    Target("npz", "flow", "flow/000002.npz", "flip", "segment", read_npz, "jdof_pipe.npzio.load_npz"),
    Target("parquet", "export-gt", "index/000001.parquet", "flip", "evaluate-depth", read_gt_index,
           "jdof_pipe.evaluation.gt_entry.index_rows"),
    Target("checkpoint", "train", "checkpoint.pt", "flip", "evaluate-depth", read_checkpoint,
           "jdof_pipe.checkpoint.load_checkpoint"),
)


def tar_data_end(path: Path) -> int:
    """Bytes up to the end of a tar's first end-of-archive block: cutting anywhere before it loses
    data or the end marker (the zero padding after it carries nothing)."""
    import tarfile

    with tarfile.open(path, "r:") as tf:
        tf.getmembers()
        return tf.offset + 512


def damage(path: Path, how: str, rng: random.Random) -> str:
    """Truncate a tar at a random point before its end marker's end, or flip random bits of one
    random byte; returns what was done."""
    data = path.read_bytes()
    if how == "truncate":
        end = tar_data_end(path)
        n = rng.randrange(1, end)
        path.write_bytes(data[:n])
        return f"truncated {len(data)} -> {n} bytes (data and end marker end at {end})"
    at, mask = rng.randrange(len(data)), rng.randrange(1, 256)
    path.write_bytes(data[:at] + bytes([data[at] ^ mask]) + data[at + 1:])
    return f"byte {at} of {len(data)} xor 0x{mask:02x}"


def _part_of(entry, rel: str) -> str:
    return next(p for p in sorted(entry.done_parts()) if rel in (entry.marker(p) or {}).get("files", {}))


def corruption_case(world: World, base_seed: int, t: Target) -> Result:
    seed = derive_seed(base_seed, "corrupt", t.fmt)
    t0 = time.perf_counter()
    cache = world.fresh_cache()
    entry = world.entry(t.stage, cache)
    victim = entry.file(t.rel)
    part = _part_of(entry, t.rel)
    original = t.reader(victim, entry)
    markers = {p: entry.marker_path(p).read_bytes() for p in entry.done_parts()}
    what = damage(victim, t.damage, random.Random(seed))
    checks: list[str] = []

    res = cli("cache", "verify", "--cache-root", str(cache))
    bad = [ln for ln in res.stdout.splitlines() if ln.startswith("BAD ")]
    ok_verify = res.returncode == 1 and bad == [f"BAD {victim}: checksum mismatch"]
    named = " naming it" if ok_verify else ": " + str(bad[:2])
    checks.append(f"verify exit {res.returncode}, {len(bad)} BAD line(s){named}")

    kind, detail = probe(t.reader, victim, entry, original)
    ok_reader = kind == "named"
    checks.append(f"{t.reader_name}: {kind} ({detail[:160]})")

    shutil.rmtree(cache / t.downstream, ignore_errors=True)  # so that the downstream stage reads the file
    res = cli("run", t.downstream, "-m", str(world.manifest), "--cache-root", str(cache), "--workers", "1")
    one, text = one_line_error(res)
    ok_down = one and str(victim) in res.stderr
    checks.append(f"`run {t.downstream}`: {text[:220]}")

    res = cli("cache", "verify", "--repair", "--cache-root", str(cache))
    ok_repair = res.returncode == 1 and f"repaired {t.stage}/{entry.key}: parts {part} will be rebuilt" in res.stdout
    checks.append(f"repair exit {res.returncode}{', dropped part ' + part if ok_repair else ': ' + res.stdout[-200:]}")
    res = cli("run", t.stage, "-m", str(world.manifest), "--cache-root", str(cache), "--workers", "1")
    n = len(markers)
    ok_rebuilt = res.returncode == 0 and f"built 1, already done {n - 1}" in res.stdout
    untouched = all(entry.marker_path(p).read_bytes() == b for p, b in markers.items() if p not in (part, "_final"))
    diff = differences(comparable(world.entry(t.stage)), comparable(entry)) if entry.is_complete() else ["(incomplete)"]
    ok_after = ok_rebuilt and untouched and not diff and entry.verify() == []
    rebuilt = f"built 1 of {n}" if ok_rebuilt else res.stdout[-200:]
    checks.append(f"`run {t.stage}` exit {res.returncode}: {rebuilt}; "
                  f"other {n - 1} markers untouched: {untouched}; outputs equal the reference: {not diff}")
    passed = ok_verify and ok_reader and ok_down and ok_after and ok_repair
    action = f"{what} of {t.stage}'s `{t.rel}` (part {part})"
    expected = (f"verify exit 1 naming it; {t.reader_name} raises a UserError naming it; `run {t.downstream}` exit 2 "
                "naming it; verify --repair + run rebuild only that part")
    return Result(f"corrupt-{t.fmt}", "corrupt", action, expected, "; ".join(checks), passed, seed,
                  time.perf_counter() - t0, {"reader": kind})


def corruption_cases(world: World, base_seed: int) -> list[Result]:
    assert all(t.stage in STAGES and t.downstream in STAGES for t in TARGETS)
    return [corruption_case(world, base_seed, t) for t in TARGETS]
