"""The GPU path at the paper's size: inference, a training step, peak memory and the data wait.

At 352 x 1216 with the paper's nets (``models: paper``, 93.2 M parameters) on the device (default
``auto``: CUDA when there is one), with bf16 autocast and channels_last on CUDA (``--no-amp`` for
float32) and ``--compile`` for ``torch.compile``, it measures

  (a) inference: DepthNet + FlowNet forward, ms per frame (batch ``--batch``), device tensors;
  (b) one training step of the paper's method (``train_step``: the region copies of every sample as
      one batch, both directions, the three nets' backward and Adam steps), ms per sample;
  (c) peak device memory of (b) (``torch.cuda.max_memory_allocated``; the CPU: peak RSS);
  (d) the data-wait share of a step when the shard reader feeds it: webdataset shards of JPEG
      triplets written here, ``TripletStream`` + ``DataLoader`` (``--workers`` processes, pinned
      memory), the wait for each batch over the whole step.

``--tiny`` runs the same code at 96 x 32 with the demo nets and a few steps: what CI runs on the CPU
to keep this script working. Prints a table beside the machine; ``--json OUT`` writes the figures.

    python benchmarks/gpu.py [--tiny] [--device cuda] [--batch 4] [--steps 20] [--workers 8] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _machine import cores, cpu_model  # noqa: E402

from jdof_pipe.data.shardfmt import TripletSample  # noqa: E402
from jdof_pipe.data.stream import TripletStream, join_npz, npz_lookup  # noqa: E402
from jdof_pipe.data.tarwriter import write_shard  # noqa: E402
from jdof_pipe.device import resolve_device  # noqa: E402
from jdof_pipe.models import JointNets, ModelConfig  # noqa: E402
from jdof_pipe.npzio import save_npz  # noqa: E402
from jdof_pipe.speed import autocast_for, frames_in, prepare  # noqa: E402
from jdof_pipe.train.batch import collate, to_device  # noqa: E402
from jdof_pipe.train.config import TrainConfig  # noqa: E402
from jdof_pipe.train.nets import plain  # noqa: E402
from jdof_pipe.train.optim import build_optimizers  # noqa: E402
from jdof_pipe.train.step import train_step  # noqa: E402
from stages.train import STAGE as TRAIN  # noqa: E402


def write_world(folder: Path, n: int, h: int, w: int, per_shard: int = 16) -> tuple[list[str], list[int], dict]:
    """``n`` textured JPEG triplets in shards and one dynamic box per sample's labels (npz)."""
    rng = np.random.default_rng(0)
    paths, counts, labels = [], [], {}
    for s in range(0, n, per_shard):
        items = []
        for i in range(s, min(n, s + per_shard)):
            base = rng.integers(0, 255, (h // 4 + 1, w // 4 + 1, 3), dtype=np.uint8)
            frames = [np.ascontiguousarray(np.kron(base, np.ones((4, 4, 1), np.uint8))[dy:dy + h, dx:dx + w])
                      for dy, dx in ((0, 0), (1, 2), (2, 4))]
            K = np.array([[0.58 * w, 0, w / 2], [0, 1.92 * h, h / 2], [0, 0, 1]], np.float32)
            items.append(TripletSample(f"s{i:05d}", *frames, K, {}))
            lab = np.zeros((h, w), np.uint8)
            lab[h // 3:2 * h // 3, w // 3:w // 2] = 1
            labels[f"s{i:05d}"] = lab
        paths.append(str(folder / f"{s // per_shard:04d}.tar"))
        write_shard(paths[-1], items, image_format="jpg")
        counts.append(len(items))
    save_npz(folder / "labels.npz", labels)
    return paths, counts, npz_lookup([folder / "labels.npz"])


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def inference_ms(nets: JointNets, device: torch.device, amp: bool, batch: int, h: int, w: int,
                 repeats: int) -> float:
    """DepthNet + FlowNet forward on device tensors, ms per frame (best of ``repeats``)."""
    cl = amp and device.type == "cuda"
    x = frames_in(torch.rand(batch, 3, h, w, device=device), cl)
    pair = frames_in(torch.rand(batch, 6, h, w, device=device), cl)
    ctx = autocast_for(device, amp)
    best = float("inf")
    with torch.inference_mode():
        for i in range(repeats + 2):
            sync(device)
            t = time.perf_counter()
            with ctx():
                nets.depth(x)
                nets.flow(pair)
            sync(device)
            if i >= 2:
                best = min(best, time.perf_counter() - t)
    return best / batch * 1e3


def train_figures(nets: JointNets, cfg: TrainConfig, device: torch.device, amp: bool, loader, steps: int) -> dict:
    """Per step: the wait for the loader's batch and the whole step; ms per sample, wait share, peak memory."""
    optims, _ = build_optimizers(nets, cfg)
    tnets, ctx, cl = plain(nets), autocast_for(device, amp), amp and device.type == "cuda"
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    waits, totals, samples = [], [], 0
    it = iter(loader)
    for k in range(steps + 2):
        sync(device)
        t0 = time.perf_counter()
        raw = next(it)
        batch = to_device(raw, device, cl)
        t1 = time.perf_counter()
        train_step(tnets, optims, batch, cfg, ctx(), epoch=0.0, step=k)
        sync(device)
        t2 = time.perf_counter()
        if k >= 2:  # the first steps pay allocator and cuDNN set-up
            waits.append(t1 - t0)
            totals.append(t2 - t0)
            samples += batch.size
    peak = (torch.cuda.max_memory_allocated(device) if device.type == "cuda"
            else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
    return {"step_ms_per_sample": sum(totals) / samples * 1e3, "data_wait_share": sum(waits) / sum(totals),
            "peak_memory_gb": peak / 1e9, "steps": steps}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tiny", action="store_true", help="96x32, demo nets, 3 steps (the CPU check CI runs)")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--batch", type=int, default=4, help="samples per step (and frames per inference batch)")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--workers", type=int, default=8, help="DataLoader worker processes")
    ap.add_argument("--no-amp", dest="amp", action="store_false", help="float32 on CUDA")
    ap.add_argument("--compile", action="store_true", help="torch.compile the nets")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    h, w, preset = (32, 96, "demo") if args.tiny else (352, 1216, "paper")
    steps, workers = (3, min(args.workers, 1)) if args.tiny else (args.steps, args.workers)
    device = resolve_device(args.device, "--device")
    models = ModelConfig.from_dict(preset)
    torch.manual_seed(0)
    nets = JointNets(models)
    fast = args.amp and device.type == "cuda"
    for net in (nets.depth, nets.pose, nets.flow):
        prepare(net, device, channels_last=fast or device.type == "cpu", compile=args.compile)
    params = sum(p.numel() for p in nets.parameters()) / 1e6
    cfg = TrainConfig.from_params({**TRAIN.defaults(), "models": preset, "batch_size": args.batch,
                                   "depth_input": "full", "max_regions": 3, "device": device.type})
    with tempfile.TemporaryDirectory(prefix="jdof-gpu-bench-") as tmp:
        n = args.batch * (steps + 2)
        paths, counts, lookup = write_world(Path(tmp), n, h, w)
        stream = TripletStream(paths, counts, seed=0, rank=0, world_size=1, batch_size=args.batch,
                               steps=[partial(join_npz, lookup=lookup)])
        loader = torch.utils.data.DataLoader(stream, batch_size=args.batch, num_workers=workers, collate_fn=collate,
                                             pin_memory=device.type == "cuda",
                                             prefetch_factor=4 if workers else None)
        inf = inference_ms(nets, device, args.amp, args.batch, h, w, repeats=2 if args.tiny else 20)
        figures = train_figures(nets, cfg, device, args.amp, loader, steps)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else f"CPU: {cpu_model()}, {cores()}"
    out = {"device": name, "size": [h, w], "models": preset, "params_millions": round(params, 1),
           "amp": fast, "compile": args.compile, "batch": args.batch, "workers": workers,
           "inference_ms_per_frame": inf, **figures}
    print(f"machine: {name}; torch {torch.__version__}; {h}x{w}, {preset} nets ({params:.1f} M parameters), "
          f"batch {args.batch}, {'bf16 autocast + channels_last' if fast else 'float32'}"
          f"{', torch.compile' if args.compile else ''}, {workers} loader workers")
    print(f"{'figure':<46}{'measured':>12}{'target':>16}")
    for label, value, target in (
            ("inference DepthNet + FlowNet (ms/frame)", inf, "<= 10 (H100)"),
            ("training step (ms/sample)", figures["step_ms_per_sample"], "-"),
            ("peak memory of a step (GB)", figures["peak_memory_gb"], "-"),
            ("data wait / step (share)", figures["data_wait_share"], "< 0.05")):
        print(f"{label:<46}{value:>12.3f}{target:>16}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
