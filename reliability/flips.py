"""Case 2, swept: many seeded damages of one file per format, each read back by the library reader.

Complements :mod:`reliability.corrupt` (one damage, the whole CLI workflow) with the reader's
behaviour over the whole file: per damage, :func:`reliability.readers.probe` classifies the
reaction. Pass: never a ``crash`` (a traceback) and never an ``unnamed`` error; ``silent`` reads
are counted, not failed, for the formats that carry no checksum over the data (tar members,
Parquet without page checksums) -- ``cache verify`` is what catches those, by sha256, and the
cache's own Parquet reader (``index_rows``) checks the marker's sha256 first. Damage is done in
place in a fresh copy of the entry and undone after each probe.
"""

from __future__ import annotations

import contextlib
import os
import random
import tempfile
import time
from pathlib import Path
from typing import Iterator

from reliability.readers import Reader, probe, read_checkpoint, read_gt_index, read_npz, read_parquet, read_tar
from reliability.record import Result, derive_seed
from reliability.world import World

SWEEPS: tuple[tuple[str, str, str, str, Reader, str], ...] = (
    ("tar-truncate", "shard", "shards/000000.tar", "truncate", read_tar, "index_shard + decode"),
    ("tar-flip", "shard", "shards/000000.tar", "flip", read_tar, "index_shard + decode"),
    ("npz-flip", "flow", "flow/000000.npz", "flip", read_npz, "load_npz"),
    ("parquet-flip", "export-gt", "index/000000.parquet", "flip", read_parquet, "parquetio.read_table (no sha256)"),
    ("gt-index-flip", "export-gt", "index/000000.parquet", "flip", read_gt_index, "gt_entry.index_rows (sha256)"),
    ("checkpoint-flip", "train", "checkpoint.pt", "flip", read_checkpoint, "load_checkpoint"),
)
KINDS = ("named", "identical", "silent", "unnamed", "crash")


@contextlib.contextmanager
def captured_fd2(out: list[str]) -> Iterator[None]:
    """Collect what native code (libjpeg's "Corrupt JPEG data" warnings) writes to fd 2."""
    with tempfile.TemporaryFile() as tmp:
        saved = os.dup(2)
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            out.extend(tmp.read().decode(errors="replace").splitlines())


def sweep(world: World, base_seed: int, name: str, stage: str, rel: str, how: str, reader: Reader,
          reader_name: str, n: int) -> Result:
    seed = derive_seed(base_seed, "sweep", name)
    rng = random.Random(seed)
    t0 = time.perf_counter()
    cache = world.fresh_cache((stage,))
    entry = world.entry(stage, cache)
    path: Path = entry.file(rel)
    data = path.read_bytes()
    original = reader(path, entry)
    counts = dict.fromkeys(KINDS, 0)
    examples: dict[str, str] = {}
    native: list[str] = []
    with captured_fd2(native):
        _damage_and_probe(reader, entry, path, data, original, how, rng, n, counts, examples)
    ok = counts["crash"] == 0 and counts["unnamed"] == 0
    obs = ", ".join(f"{k} {v}" for k, v in counts.items() if v)
    bad = [f"{k} e.g. {examples[k]}" for k in ("crash", "unnamed", "silent") if counts[k]]
    if bad:
        obs += "; " + "; ".join(bad)
    if native:
        obs += f"; {len(native)} lines from native decoders on stderr (e.g. {native[0][:60]!r})"
    action = (f"{n} seeded {'truncations' if how == 'truncate' else 'random-byte xors'} of {stage}'s "
              f"`{rel}` ({len(data)} bytes), each read by {reader_name}")
    return Result(f"sweep-{name}", "corrupt", action,
                  "no traceback and no error that fails to name the file; silent reads counted",
                  obs, ok, seed, time.perf_counter() - t0, counts)


def _damage_and_probe(reader: Reader, entry: object, path: Path, data: bytes, original: object, how: str,
                      rng: random.Random, n: int, counts: dict[str, int], examples: dict[str, str]) -> None:
    for _ in range(n):
        if how == "truncate":
            cut = rng.randrange(0, len(data))
            path.write_bytes(data[:cut])
            where = f"cut at {cut}"
        else:
            at, mask = rng.randrange(len(data)), rng.randrange(1, 256)
            path.write_bytes(data[:at] + bytes([data[at] ^ mask]) + data[at + 1:])
            where = f"byte {at}"
        kind, detail = probe(reader, path, entry, original)
        counts[kind] += 1
        examples.setdefault(kind, f"{where}: {detail[:120]}")
        path.write_bytes(data)


def sweep_cases(world: World, base_seed: int, n: int) -> list[Result]:
    return [sweep(world, base_seed, *s, n=n) for s in SWEEPS]
