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
  >= ``--min-motion`` px; ``jdof_pipe.segmentation.evaluate``), their mean best-region IoU and
  the share with IoU >= 0.6;
* ``all``: every moving car with at least the scaled min_area px in frame t, and its mean IoU;
* ``static kept``: the fraction of static pixels (not a moving car) labelled 0, mean over frames,
  and the share of frames where it is >= 0.9.

``--kinds`` adds the qualifying cars' mean IoU per car kind (oncoming, lead, crossing).
``--dis OPTION=VALUE`` (repeatable) overrides one more DIS setting (names: ``jdof_pipe.flow.dis.OPTIONS``,
e.g. ``--dis finest_scale=0``); ``--seed-offset N`` scores another world of the same manifest (the
synth stage's ``seed_offset``): the demo's DIS settings were chosen on ``--seed-offset 1``.

    python benchmarks/segment_iou.py [-m manifests/synthetic-demo.yaml] [--cache-root DIR] [--kinds]
                                     [--dis OPTION=VALUE ...] [--seed-offset N]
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
from jdof_pipe.segmentation.evaluate import MIN_MOTION_PX
from jdof_pipe.segmentation.synth_frames import SynthFrame
from jdof_pipe.segmentation.synth_score import score_world

KINDS = ("oncoming", "lead", "crossing")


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
    args = ap.parse_args()
    cv2.setNumThreads(1)
    reg = Registry.from_entry_points()
    man = load_manifest(args.manifest, reg, args.cache_root)
    if args.seed_offset is not None:
        man.stage_params.setdefault("synth", {})["seed_offset"] = args.seed_offset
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


if __name__ == "__main__":
    main()
