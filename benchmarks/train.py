"""Training-step cost: k dynamic regions per sample, data-wait fraction; and the demo acceptance run.

``python benchmarks/train.py steps`` builds random-textured 416x128 triplets (shards + label maps
with k rectangular dynamic regions per sample, k = 0, 1, 3) and prints, for the demo nets:

* the time of one joint step (region batch, one forward per net, objectives, backward, three
  Adam steps) for k = 0, 1, 3, and ``ratio = t(k) / ((k + 1) t(0))``: the k = 0 step is a single
  masked pass (one masked copy per sample); target <= 1.1;
* the fraction of a step spent waiting for data with the real reader (shards + label join) for
  DataLoader workers 0 and 1, measured by the training loop itself; target < 5 %.

``python benchmarks/train.py demo [--epochs N]`` runs the demo manifest (``manifests/
synthetic-demo.yaml`` plus a ``train`` stage) in a temporary cache and prints each loss term's
first- and last-epoch means and the AbsRel (benchmark protocol on the synthetic world's test
split) of the untrained and the trained DepthNet.

Run from the repository root with the package importable (``PYTHONPATH=.`` or an editable install).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import cv2
import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _machine import cpu_model  # noqa: E402  (benchmarks/ is on sys.path when run as a script)
from jdof_pipe.checkpoint import load_checkpoint  # noqa: E402
from jdof_pipe.data.stream import TripletStream, join_npz, npz_lookup  # noqa: E402
from jdof_pipe.data.tarwriter import write_shard  # noqa: E402
from jdof_pipe.models import JointNets  # noqa: E402
from jdof_pipe.npzio import save_npz  # noqa: E402
from jdof_pipe.train.batch import collate, to_device  # noqa: E402
from jdof_pipe.train.config import TrainConfig  # noqa: E402
from jdof_pipe.device import resolve_device  # noqa: E402
from jdof_pipe.train.ddp import DistEnv, autocast, place  # noqa: E402
from jdof_pipe.train.epoch import Trainer, run_epoch  # noqa: E402
from jdof_pipe.train.malloc import keep_freed_memory  # noqa: E402
from jdof_pipe.train.nets import plain  # noqa: E402
from jdof_pipe.train.optim import build_optimizers  # noqa: E402
from jdof_pipe.train.state import TrainState  # noqa: E402
from jdof_pipe.train.step import train_step  # noqa: E402


def machine(device: torch.device) -> str:
    model = cpu_model()
    gpu = f", GPU {torch.cuda.get_device_name(device)}" if device.type == "cuda" else ""
    return (f"{model}, {os.cpu_count()} cores, torch {torch.__version__}, {torch.get_num_threads()} "
            f"threads{gpu}; device {device}")


def textured(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """(h, w, 3) uint8 multi-scale noise (compresses and decodes like a photo, unlike white noise)."""
    acc = np.zeros((h, w, 3), np.float32)
    for step, amp in ((2, 0.3), (8, 0.4), (32, 0.3)):
        coarse = rng.random((h // step + 2, w // step + 2, 3), dtype=np.float32)
        acc += amp * cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    return np.clip(acc * 255, 0, 255).astype(np.uint8)


def region_labels(k: int, h: int, w: int) -> np.ndarray:
    """(h, w) uint8: k disjoint rectangles (labels 1..k, each ~1/(2k+2) of the width) on label 0."""
    lab = np.zeros((h, w), np.uint8)
    width = w // (2 * k + 2) if k else 0
    for r in range(1, k + 1):
        x0 = (2 * r - 1) * width
        lab[h // 4: 3 * h // 4, x0: x0 + width] = r
    return lab


def make_data(folder: Path, n: int, k: int, size: tuple[int, int]) -> tuple[list[str], list[int], Path]:
    w, h = size
    rng = np.random.default_rng(k)
    K = np.array([[0.58 * w, 0, w / 2], [0, 1.92 * h, h / 2], [0, 0, 1]])
    frames = [textured(rng, h, w) for _ in range(n + 2)]
    items = [(f"s{i:05d}", frames[i], frames[i + 1], frames[i + 2], K, {}) for i in range(n)]
    tar = folder / f"k{k}.tar"
    info = write_shard(tar, items)
    labels = folder / f"k{k}.npz"
    save_npz(labels, {key: region_labels(k, h, w) for key, *_ in items})
    return [str(tar)], [info.count], labels


def config(batch_size: int, models: str, num_workers: int = 0) -> TrainConfig:
    from stages.train import STAGE

    return TrainConfig.from_params({**STAGE.defaults(), "models": models, "batch_size": batch_size,
                                    "num_workers": num_workers, "device": "cpu"})


def step_times(args: argparse.Namespace, device: torch.device, tmp: Path) -> list[tuple[int, float]]:
    """Median step time per k; the k's alternate within each round so that load from other
    processes on a shared machine hits all of them alike."""
    cfg = config(args.batch_size, args.models)
    env = DistEnv(0, 1, 0, device, amp=device.type == "cuda")
    torch.manual_seed(0)
    nets = place(JointNets(cfg.models), env)
    optims, _ = build_optimizers(nets, cfg)
    ks = (0, 1, 3)
    batches = {}
    for k in ks:
        shards, counts, labels = make_data(tmp, args.batch_size, k, args.size)
        stream = TripletStream(shards, counts, batch_size=args.batch_size,
                               steps=[partial(join_npz, lookup=npz_lookup([labels]))])
        batches[k] = to_device(collate(list(stream)), device, env.channels_last)
    times: dict[int, list[float]] = {k: [] for k in ks}
    for i in range(args.warmup + args.repeats):
        for k in ks:
            if device.type == "cuda":
                torch.cuda.synchronize()
            t0 = time.perf_counter()
            train_step(plain(nets), optims, batches[k], cfg, autocast(env))
            if device.type == "cuda":
                torch.cuda.synchronize()
            if i >= args.warmup:
                times[k].append(time.perf_counter() - t0)
    return [(k, statistics.median(times[k])) for k in ks]


def data_wait(args: argparse.Namespace, device: torch.device, tmp: Path, workers: int) -> float:
    k = 1
    cfg = config(args.batch_size, args.models, workers)
    env = DistEnv(0, 1, 0, device, amp=device.type == "cuda")
    n = args.batch_size * args.wait_steps
    shards, counts, labels = make_data(tmp, n, k, args.size)
    stream = TripletStream(shards, counts, batch_size=args.batch_size,
                           steps=[partial(join_npz, lookup=npz_lookup([labels]))])
    loader = torch.utils.data.DataLoader(stream, batch_size=args.batch_size, num_workers=workers,
                                         collate_fn=collate, prefetch_factor=4 if workers else None)
    torch.manual_seed(0)
    nets = place(JointNets(cfg.models), env)
    optims, _ = build_optimizers(nets, cfg)
    state = TrainState()
    rows = run_epoch(Trainer(cfg, env, plain(nets), optims, state, None, lambda: None), loader,
                     args.wait_steps, len(stream))
    return float(np.mean([r["data_wait"] for r in rows[1:]]))  # the first step also starts workers


def steps(args: argparse.Namespace) -> None:
    device = resolve_device(args.device)
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(1)
    if device.type == "cpu" and not args.no_mallopt:
        keep_freed_memory()  # as the trainer does on CPU
    with tempfile.TemporaryDirectory() as tmp:
        times = step_times(args, device, Path(tmp))
        waits = {w: data_wait(args, device, Path(tmp), w) for w in (0, 1)}
    w, h = args.size
    print(f"machine: {machine(device)}")
    print(f"nets: {args.models}, {w}x{h}, batch {args.batch_size}, median of {args.repeats} steps"
          f"{', glibc defaults' if args.no_mallopt else ', freed memory kept (jdof_pipe.train.malloc)'}")
    print(f"{'k dynamic regions':>18} {'copies/sample':>14} {'step (s)':>10} {'ratio t(k)/((k+1)t(0))':>24}")
    t0 = times[0][1]
    for k, t in times:
        print(f"{k:>18d} {k + 1:>14d} {t:>10.3f} {t / ((k + 1) * t0):>24.3f}")
    print("target: ratio <= 1.10")
    for nw, frac in waits.items():
        print(f"data wait, DataLoader workers={nw}, k=1: {100 * frac:.2f} % of a step (target < 5 %)")


def demo(args: argparse.Namespace) -> None:
    import yaml

    from jdof_pipe.manifest import load_manifest
    from jdof_pipe.registry import Registry
    from jdof_pipe.resolve import resolve
    from jdof_pipe.runner import run
    from jdof_pipe.train.evaluate import evaluate_depth, load_eval_set
    from jdof_pipe.train.rng import seed_all

    torch.set_num_threads(args.threads)
    keep_freed_memory()
    body = yaml.safe_load((ROOT / "manifests/synthetic-demo.yaml").read_text())
    body["stages"]["train"] = {"params": {"epochs": args.epochs, "batch_size": args.batch_size,
                                          "refresh_every": args.refresh_every, "num_workers": 1,
                                          "device": args.device, "models": args.models}}
    folder = Path(args.cache or tempfile.mkdtemp(prefix="jdof-train-demo-"))
    folder.mkdir(parents=True, exist_ok=True)
    mpath = folder / "manifest.yaml"
    mpath.write_text(yaml.safe_dump(body))
    from stages.train import STAGE

    found = Registry.from_entry_points()
    reg = Registry({**{n: found.get(n) for n in found.names()}, "train": STAGE})  # also before it is registered
    m = load_manifest(mpath, reg, cache_root=folder / "cache")
    t0 = time.perf_counter()
    run(m, reg, ["train"], echo=print)
    seconds = time.perf_counter() - t0
    nodes = resolve(m, reg, ["train"])
    entry, synth = nodes["train"].entry, nodes["synth"].entry
    summary = json.loads(entry.file("summary.json").read_text())
    cfg = TrainConfig.from_params(nodes["train"].params)
    split = synth.path / "splits" / body["stages"]["synth"]["params"].get("split", "demo") / "test_files.txt"
    shard_p = body["stages"]["shard"]["params"]
    samples = load_eval_set(synth.path, split, (shard_p["width"], shard_p["height"]))
    seed_all(m.seed + cfg.seed_offset)
    untrained = JointNets(cfg.models)
    trained = JointNets(cfg.models)
    trained.depth.load_state_dict(load_checkpoint(entry.file("checkpoint.pt"), kind="train")["models"]["depth"])
    before = evaluate_depth(untrained.depth, samples, cfg.models.min_depth, cfg.models.max_depth)
    after = evaluate_depth(trained.depth, samples, cfg.models.min_depth, cfg.models.max_depth)
    print(f"machine: {machine(torch.device('cpu'))}; wall time (incl. upstream stages) {seconds:.0f} s")
    print(f"{summary['steps']} steps, {args.epochs} epochs, mask entries per epoch: {summary['mask_entries']}")
    probe = summary.get("probe") or {"initial": {}, "final": {}}  # same samples and masks before / after
    print(f"{'term':>10} {'first epoch':>12} {'last epoch':>12} {'probe init':>12} {'probe final':>12}")
    for t in ("ph", "flow_dp", "flow_net", "total"):
        pi, pf = probe["initial"].get(t, float("nan")), probe["final"].get(t, float("nan"))
        print(f"{t:>10} {summary['first_epoch'][t]:>12.4f} {summary['final_epoch'][t]:>12.4f} {pi:>12.4f} {pf:>12.4f}")
    print(f"AbsRel on {len(samples)} test frames: untrained {before['abs_rel']:.4f}, trained {after['abs_rel']:.4f}"
          f" (a1 {before['a1']:.3f} -> {after['a1']:.3f})")
    print(f"outputs: {entry.path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("steps", help="step time vs k and the data-wait fraction")
    s.add_argument("--batch-size", type=int, default=4)
    s.add_argument("--size", type=lambda v: tuple(int(x) for x in v.split("x")), default=(416, 128),
                   help="WxH (default 416x128)")
    s.add_argument("--repeats", type=int, default=5)
    s.add_argument("--warmup", type=int, default=1)
    s.add_argument("--wait-steps", type=int, default=8, help="steps timed for the data-wait fraction")
    s.add_argument("--no-mallopt", action="store_true", help="leave glibc's malloc settings alone")
    d = sub.add_parser("demo", help="train on the demo manifest; loss terms and AbsRel before/after")
    d.add_argument("--epochs", type=int, default=6)
    d.add_argument("--batch-size", type=int, default=4)
    d.add_argument("--refresh-every", type=int, default=3)
    d.add_argument("--cache", default=None, help="folder for the manifest copy and cache (default: a temp dir)")
    for p in (s, d):
        p.add_argument("--models", default="demo", help="preset name")
        p.add_argument("--device", default="cpu", choices=("cpu", "cuda", "auto"))
        p.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = ap.parse_args()
    (steps if args.cmd == "steps" else demo)(args)


if __name__ == "__main__":
    main()
