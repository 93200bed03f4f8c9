"""Motion segmentation vs exact ground truth on the synthetic world: IoU per moving car.

Builds (or reuses) the synth entry of a manifest (default: the demo), then for every frame t with
a successor segments

* (a) the exact GT flow;
* (a') the GT flow only where it is valid (visible in both frames), the rest inpainted from it (row
  ``GT visible``): the ceiling of any two-frame flow method, which cannot measure where an occluded
  or out-of-view pixel went;
* (b) when the manifest overrides any DIS setting, DIS flow with the bare preset (row ``DIS medium``);
* (c) DIS flow as the ``flow`` stage computes it (``jdof_pipe.flow.dis.DisFlow.from_params``: the
  manifest's ``dis_preset`` and ``dis_<option>`` overrides; row ``DIS+medium``),

in every mode (paper, residual, hybrid), and prints per row:

* ``qual``: moving cars whose independent motion is visible in the flow (at least the scaled
  min_area px, at least half of them visible in both frames, median |GT flow - static-point flow|
  >= ``--min-motion`` px; ``benchmarks/seg_score.py``), their mean best-region IoU and
  the share with IoU >= 0.6;
* ``all``: every moving car with at least the scaled min_area px in frame t, and its mean IoU;
* ``static kept``: the fraction of static pixels (not a moving car) labelled 0, mean over frames,
  and the share of frames where it is >= 0.9.

``--kinds`` adds the qualifying cars' mean IoU per car kind (oncoming, lead, crossing);
``--by-motion`` a second table: the qualifying cars' mean IoU per bucket of independent motion
(:data:`MOTION_BUCKETS` px), which separates a flow method's accuracy from the scene's difficulty.
``--size WxH`` renders the world at another size (e.g. the paper's ``1216x352``; the minimum
area, the mean-filter kernels and the outline gap scale with it, ``jdof_pipe.segmentation.scale``)
and ``--drives N`` renders fewer drives (a quicker run at a large size).
``--dis OPTION=VALUE`` (repeatable) overrides one more DIS setting (names: ``jdof_pipe.flow.dis.OPTIONS``,
e.g. ``--dis finest_scale=0``); ``--seed-offset N`` scores another world of the same manifest (the
synth stage's ``seed_offset``): the demo's DIS settings were chosen on ``--seed-offset 1``.

    python benchmarks/segment_iou.py [-m manifests/synthetic-demo.yaml] [--cache-root DIR] [--kinds]
                                     [--dis OPTION=VALUE ...] [--seed-offset N] [--by-motion]
                                     [--size WxH] [--drives N]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
import yaml

from _machine import cpu_model  # benchmarks/ is on sys.path when run as a script
from jdof_pipe.flow.dis import OPTIONS, DisFlow, stage_options
from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.segmentation.synth_frames import SynthFrame
from seg_score import MIN_MOTION_PX, Tally, score_world  # benchmarks/ is on sys.path

KINDS = ("oncoming", "lead", "crossing")
MOTION_BUCKETS = (2.0, 4.0, 10.0)  # lower edges (px); the last bucket is open


def dis_source(preset: str, options: dict[str, Any]) -> Callable[[SynthFrame], np.ndarray]:
    """The flow stage's DIS: ``preset`` with the ``options`` overrides (``DisFlow``)."""
    dis = DisFlow(preset, **options)
    return lambda f: dis(f.rgb, f.rgb_next)


def visible_gt(f: SynthFrame) -> np.ndarray:
    """GT flow ``(H, W, 2)`` where valid; elsewhere (occluded, out of view, sky) inpainted from it."""
    hole = (~f.valid).astype(np.uint8)
    out = [cv2.inpaint(np.ascontiguousarray(f.flow[..., c]), hole, 3, cv2.INPAINT_TELEA) for c in range(2)]
    return np.where(f.valid[..., None], f.flow, np.stack(out, axis=-1))


def parse_option(text: str) -> tuple[str, Any]:
    """``"name=value"`` -> ``(name, value)`` with value parsed as YAML (``4``, ``10.0``, ``false``)."""
    name, eq, value = text.partition("=")
    if not eq or name not in OPTIONS:
        raise argparse.ArgumentTypeError(f"expected OPTION=VALUE with OPTION one of {', '.join(OPTIONS)}")
    return name, yaml.safe_load(value)


def parse_size(text: str) -> tuple[int, int]:
    """``"1216x352"`` -> ``(1216, 352)`` (width, height, each at least 16 px)."""
    w, x, h = text.lower().partition("x")
    if not (x and w.isdigit() and h.isdigit() and min(int(w), int(h)) >= 16):
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT (at least 16x16), got {text!r}")
    return int(w), int(h)


def motion_buckets(tally: Tally) -> list[str]:
    """``mean IoU/count`` of the qualifying cars per :data:`MOTION_BUCKETS` bucket of independent motion."""
    cars = [c for _, c in tally.cars if c.qualifies]
    edges = (*MOTION_BUCKETS, float("inf"))
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        v = [c.iou for c in cars if lo <= c.motion < hi]
        out.append(f"{np.mean(v):.2f}/{len(v)}" if v else "-")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-m", "--manifest", default="manifests/synthetic-demo.yaml")
    ap.add_argument("--cache-root", default=None)
    ap.add_argument("--min-area", type=float, default=None, help="px at 352x1216 (default: the manifest's)")
    ap.add_argument("--min-motion", type=float, default=MIN_MOTION_PX, help="px of independent motion")
    ap.add_argument("--dis", type=parse_option, action="append", default=[], metavar="OPTION=VALUE",
                    help="override one DIS setting on top of the manifest's")
    ap.add_argument("--seed-offset", type=int, default=None, help="score the world with this synth seed_offset")
    ap.add_argument("--kinds", action="store_true", help="also print the mean IoU per car kind")
    ap.add_argument("--by-motion", action="store_true",
                    help="also print the mean IoU per bucket of the cars' independent motion")
    ap.add_argument("--size", type=parse_size, default=None, metavar="WxH",
                    help="render the world at this size (default: the manifest's synth width x height)")
    ap.add_argument("--drives", type=int, default=None, help="render this many drives (default: the manifest's)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    reg = Registry.from_entry_points()
    man = load_manifest(args.manifest, reg, args.cache_root)
    if args.seed_offset is not None:
        man.stage_params.setdefault("synth", {})["seed_offset"] = args.seed_offset
    if args.size is not None:
        man.stage_params.setdefault("synth", {}).update(width=args.size[0], height=args.size[1])
    if args.drives is not None:
        man.stage_params.setdefault("synth", {})["drives"] = args.drives
    run(man, reg, ["synth"], echo=lambda _: None)
    root = resolve(man, reg, ["synth"])["synth"].entry.path
    seg = man.stage_params.get("segment", {})
    flow = man.stage_params.get("flow", {})
    preset = flow.get("dis_preset", "medium")
    options = {**stage_options(flow), **dict(args.dis)}
    min_area = args.min_area if args.min_area is not None else seg.get("min_area", 3000)
    sources = {"exact GT": lambda f: f.flow, "GT visible": visible_gt}
    if options:
        sources[f"DIS {preset}"] = dis_source(preset, {})
    sources["DIS" + ("+" if options else " ") + preset] = dis_source(preset, options)
    threshold = seg.get("threshold", 0.5)
    modes = {m: {"mode": m, "threshold": threshold} for m in ("paper", "residual", "hybrid")}
    t0 = time.perf_counter()
    scores = score_world(root, sources, modes, min_area=min_area, min_motion=args.min_motion)
    frames = len(next(iter(scores.values())).kept)
    print(f"machine: {cpu_model()}; {frames} frames of {root}; "
          f"configured mode: {seg.get('mode', 'paper')}; min_area {min_area} (at 352x1216, scaled); "
          f"min motion {args.min_motion} px; DIS+: {preset} with "
          f"{' '.join(f'{k}={v}' for k, v in options.items()) or 'no overrides'}; "
          f"{time.perf_counter() - t0:.1f} s")
    head = (f"{'flow':<12} {'mode':<9} {'qual':>5} {'mean IoU':>9} {'IoU>=0.6':>9} {'all':>5} {'mean IoU':>9}"
            f" {'static kept':>12} {'frames>=0.9':>12}")
    if args.kinds:
        head += "".join(f" {k:>9}" for k in KINDS)
    print(head)
    for (source, mode), tally in scores.items():
        s = tally.summary()
        line = (f"{source:<12} {mode:<9} {s['qualifying']:>5} {s['mean_iou']:>9.3f} {s['hit_rate']:>9.1%} "
                f"{s['all']:>5} {s['mean_iou_all']:>9.3f} {s['kept']:>12.3f} {s['kept_frames']:>12.1%}")
        if args.kinds:
            for k in KINDS:
                v = tally.ious(True, k)
                line += f" {v.mean():>5.2f}/{len(v):<3}" if v.size else f" {'-':>9}"
        print(line)
    if args.by_motion:
        edges = (*MOTION_BUCKETS, float("inf"))
        names = [f"{lo:g}-{hi:g} px" if hi != float("inf") else f">={lo:g} px" for lo, hi in zip(edges[:-1], edges[1:])]
        print(f"\nqualifying cars' mean IoU/count by independent motion\n{'flow':<12} {'mode':<9}"
              + "".join(f" {n:>11}" for n in names))
        for (source, mode), tally in scores.items():
            print(f"{source:<12} {mode:<9}" + "".join(f" {v:>11}" for v in motion_buckets(tally)))


if __name__ == "__main__":
    main()
