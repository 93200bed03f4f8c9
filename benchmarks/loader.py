"""Triplet loading throughput: the shard reader vs a monodepth2-style per-file PNG loader.

Builds, in a temporary directory, N triplets of full-size 1242x375 KITTI-like PNG frames (real
frames from ``$JDOF_REAL_DATA/kitti_raw/.../image_02/data`` replicated when the variable is set,
else synthetic multi-scale noise, replicated), writes them as shards at the working size 416x128
(JPEG q95), and prints triplets/s, single process and single thread, for

  (a) the shard reader: ``TripletStream`` (read, decode, (3, H, W) uint8 tensors, K, meta);
  (b) monodepth2-style: ``cv2.imread`` of three full-size PNGs + ``cv2.resize`` to 416x128;
  (c) the JPEG decode floor: ``cv2.imdecode`` of the three in-memory working-size JPEGs only.

Targets: a/b >= 10, a/c >= 0.70. Usage: ``python benchmarks/loader.py [--n 300] [--repeats 3]``;
run from the repository root with the package importable (``PYTHONPATH=.`` or an editable install).
"""

from __future__ import annotations

import argparse
import os
import shutil
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import torch

from _machine import cores, cpu_model  # benchmarks/ is on sys.path when run as a script
from jdof_pipe.data.stream import TripletStream
from jdof_pipe.data.tarwriter import write_shard

FULL = (1242, 375)
WORK = (416, 128)
K = np.array([[0.58 * WORK[0], 0, 0.5 * WORK[0]], [0, 1.92 * WORK[1], 0.5 * WORK[1]], [0, 0, 1]])


def real_frames() -> list[Path]:
    root = os.environ.get("JDOF_REAL_DATA")
    if not root:
        return []
    return sorted(Path(root, "kitti_raw").glob("*/*/image_02/data/*.png"))


def noise_frame(rng: np.random.Generator) -> np.ndarray:
    """(375, 1242, 3) uint8 multi-scale noise plus grain. Unlike white noise (which PNG stores
    raw and decodes 4x faster), it compresses and decodes about like a real KITTI frame."""
    w, h = FULL
    acc = rng.normal(0.0, 0.03, (h, w, 3)).astype(np.float32)
    for step, amp in ((4, 0.5), (16, 0.3), (64, 0.2)):
        coarse = rng.random((h // step + 1, w // step + 1, 3), dtype=np.float32)
        acc += amp * cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    return np.clip(acc * 255.0, 0, 255).astype(np.uint8)


def make_frames(folder: Path, n_frames: int, seed: int = 0) -> tuple[list[Path], str]:
    """Write ``n_frames`` full-size PNGs (a drive's frame sequence); returns paths and the source."""
    folder.mkdir(parents=True)
    rng = np.random.default_rng(seed)
    real = real_frames()
    if not real:
        real = [folder / f"noise{j}.png" for j in range(5)]
        for p in real:
            cv2.imwrite(str(p), noise_frame(rng), [cv2.IMWRITE_PNG_COMPRESSION, 6])
    out = []
    for j in range(n_frames):
        out.append(folder / f"{j:010d}.png")
        shutil.copyfile(real[j % len(real)], out[-1])
    source = "real KITTI frames" if real_frames() else "synthetic multi-scale noise frames"
    return out, f"{source} ({len(real)} distinct, replicated)"


def make_shards(frames: list[Path], folder: Path, n: int, per_shard: int) -> tuple[list[Path], list[int]]:
    small = [cv2.resize(cv2.imread(str(p)), WORK, interpolation=cv2.INTER_AREA)[:, :, ::-1] for p in frames]
    paths, counts = [], []
    for s0 in range(0, n, per_shard):
        items = [(f"t{i:06d}", small[i], small[i + 1], small[i + 2], K, {"frame": i + 1})
                 for i in range(s0, min(n, s0 + per_shard))]
        paths.append(folder / f"{len(paths):06d}.tar")
        counts.append(write_shard(paths[-1], items, jpeg_quality=95).count)
    return paths, counts


def best_rates(fns: list[Callable[[], int]], repeats: int) -> list[float]:
    """Best triplets/s of each ``fn`` (which returns the triplets it loaded) over ``repeats``
    rounds; the loaders alternate within a round so that load from other processes hits all."""
    best = [0.0] * len(fns)
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            t0 = time.perf_counter()
            n = fn()
            best[k] = max(best[k], n / (time.perf_counter() - t0))
    return best


def machine() -> str:
    return f"{cpu_model()}, {cores()}, 1 thread used"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=300, help="number of triplets")
    ap.add_argument("--repeats", type=int, default=3, help="timed rounds (best per loader is kept)")
    ap.add_argument("--per-shard", type=int, default=100, help="triplets per shard")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        frames, source = make_frames(Path(tmp, "drive"), args.n + 2)
        shards, counts = make_shards(frames, Path(tmp, "shards"), args.n, args.per_shard)
        t0 = time.perf_counter()
        ds = TripletStream(shards, counts, seed=0)
        index_s = time.perf_counter() - t0
        jpegs = []
        for p in shards:
            with tarfile.open(p) as tf:
                jpegs += [tf.extractfile(m).read() for m in tf.getmembers() if m.name.endswith(".jpg")]
        jpegs = [np.frombuffer(b, np.uint8) for b in jpegs]

        def shard_reader() -> int:
            return sum(1 for _ in ds)

        def monodepth2_style() -> int:
            for i in range(args.n):
                [cv2.resize(cv2.imread(str(frames[i + d])), WORK, interpolation=cv2.INTER_AREA)
                 for d in range(3)]
            return args.n

        def decode_floor() -> int:
            for b in jpegs:
                cv2.imdecode(b, cv2.IMREAD_COLOR_RGB)
            return len(jpegs) // 3

        shard_reader()  # warm the page cache and the allocator
        a, b, c = best_rates([shard_reader, monodepth2_style, decode_floor], args.repeats)
    rows = [("(a) shard reader (TripletStream)", a), ("(b) monodepth2-style PNG files", b),
            ("(c) JPEG decode floor", c)]
    print(f"\ntriplets: {args.n} from {source}; full size {FULL[0]}x{FULL[1]} PNG, shards at "
          f"{WORK[0]}x{WORK[1]} JPEG q95, {len(shards)} shards (index built in {index_s * 1e3:.0f} ms)")
    print(f"machine: {machine()}\n")
    print(f"| {'loader':34} | {'triplets/s':>10} |")
    print(f"|{'-' * 36}|{'-' * 12}|")
    for name, rate in rows:
        print(f"| {name:34} | {rate:10.1f} |")
    print(f"| {'a / b (target >= 10)':34} | {a / b:10.1f} |")
    print(f"| {'a / c (target >= 0.70)':34} | {a / c:10.2f} |")


if __name__ == "__main__":
    main()
