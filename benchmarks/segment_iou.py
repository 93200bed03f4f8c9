"""Motion segmentation vs exact ground truth on the synthetic world: IoU per moving car.

Builds (or reuses) the synth entry of a manifest (default: the demo), then for every frame t with
a successor segments (a) the exact GT flow and (b) OpenCV DIS flow (the ``flow`` stage's
``jdof_pipe.flow.dis.DisFlow`` with the manifest's ``dis_preset``), in every mode (paper,
residual, hybrid), and prints per row:

* ``qual``: moving cars whose independent motion is visible in the flow (at least the scaled
  min_area px, at least half of them visible in both frames, median |GT flow - static-point flow|
  >= ``--min-motion`` px; ``jdof_pipe.segmentation.evaluate``), their mean best-region IoU and
  the share with IoU >= 0.6;
* ``all``: every moving car with at least the scaled min_area px in frame t, and its mean IoU;
* ``static kept``: the fraction of static pixels (not a moving car) labelled 0, mean over frames,
  and the share of frames where it is >= 0.9.

``--kinds`` adds the qualifying cars' mean IoU per car kind (oncoming, lead, crossing).
``--dis-finest-scale 0`` runs DIS down to full resolution (the preset's default at this size is 1).

    python benchmarks/segment_iou.py [-m manifests/synthetic-demo.yaml] [--cache-root DIR] [--kinds]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import cv2
import numpy as np

from _machine import cpu_model  # benchmarks/ is on sys.path when run as a script
from jdof_pipe.flow.dis import PRESETS, DisFlow
from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.segmentation.evaluate import MIN_MOTION_PX
from jdof_pipe.segmentation.synth_frames import SynthFrame
from jdof_pipe.segmentation.synth_score import score_world

KINDS = ("oncoming", "lead", "crossing")


def dis_source(preset: str, finest_scale: int | None) -> Callable[[SynthFrame], np.ndarray]:
    """The flow stage's DIS (``DisFlow``), or the same preset run down to ``finest_scale``."""
    if finest_scale is None:
        dis = DisFlow(preset)
        return lambda f: dis(f.rgb, f.rgb_next)
    raw = cv2.DISOpticalFlow_create(PRESETS[preset])
    raw.setFinestScale(finest_scale)
    gray = lambda rgb: cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)  # noqa: E731
    return lambda f: raw.calc(gray(f.rgb), gray(f.rgb_next), None)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-m", "--manifest", default="manifests/synthetic-demo.yaml")
    ap.add_argument("--cache-root", default=None)
    ap.add_argument("--min-area", type=float, default=None, help="px at 352x1216 (default: the manifest's)")
    ap.add_argument("--min-motion", type=float, default=MIN_MOTION_PX, help="px of independent motion")
    ap.add_argument("--dis-finest-scale", type=int, default=None)
    ap.add_argument("--kinds", action="store_true", help="also print the mean IoU per car kind")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    reg = Registry.from_entry_points()
    man = load_manifest(args.manifest, reg, args.cache_root)
    run(man, reg, ["synth"], echo=lambda _: None)
    root = resolve(man, reg, ["synth"])["synth"].entry.path
    seg = man.stage_params.get("segment", {})
    preset = man.stage_params.get("flow", {}).get("dis_preset", "medium")
    min_area = args.min_area if args.min_area is not None else seg.get("min_area", 3000)
    sources = {"exact GT": lambda f: f.flow, f"DIS {preset}": dis_source(preset, args.dis_finest_scale)}
    threshold = seg.get("threshold", 0.5)
    modes = {m: {"mode": m, "threshold": threshold} for m in ("paper", "residual", "hybrid")}
    t0 = time.perf_counter()
    scores = score_world(root, sources, modes, min_area=min_area, min_motion=args.min_motion)
    frames = len(next(iter(scores.values())).kept)
    print(f"machine: {cpu_model()}; {frames} frames of {root}; "
          f"configured mode: {seg.get('mode', 'paper')}; min_area {min_area} (at 352x1216, scaled); "
          f"min motion {args.min_motion} px; DIS finest scale "
          f"{args.dis_finest_scale if args.dis_finest_scale is not None else 'preset'}; "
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


if __name__ == "__main__":
    main()
