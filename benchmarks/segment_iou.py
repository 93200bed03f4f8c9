"""Motion segmentation vs exact ground truth on the synthetic world: IoU per moving car.

Builds (or reuses) the synth entry of a manifest (default: the demo), then for every frame t with
a successor segments (a) the exact GT flow and (b) OpenCV DIS flow, in both modes (paper, residual),
and prints the mean best-region IoU over visible moving cars and the fraction of static pixels
kept in label 0.

    python benchmarks/segment_iou.py [-m manifests/synthetic-demo.yaml] [--cache-root DIR]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import cv2
import numpy as np

from jdof_pipe.data.frames import read_rgb
from jdof_pipe.flow.dis import DisFlow
from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.segmentation import segment_motion
from jdof_pipe.segmentation.evaluate import object_ious, static_kept


def raw_flow(path: Path) -> np.ndarray:
    """A KITTI flow PNG's flow everywhere (also where the valid bit is 0, e.g. sky)."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    return ((img[:, :, ::-1][:, :, :2].astype(np.float32) - 2**15) / 64.0)


def frames(root: Path):
    for drive in sorted(root.glob("*/*_sync")):
        moving = {o["id"] for o in json.loads((drive / "gt/objects.json").read_text()) if o["moving"]}
        for fl in sorted((drive / "gt/flow").glob("*.png")):
            t = int(fl.stem)
            img_t = drive / f"image_02/data/{t:010d}.png"
            img_t1 = drive / f"image_02/data/{t + 1:010d}.png"
            if img_t1.exists():
                obj = cv2.imread(str(drive / f"gt/obj/{t:010d}.png"), cv2.IMREAD_UNCHANGED)
                yield read_rgb(img_t), read_rgb(img_t1), raw_flow(fl), obj, moving


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-m", "--manifest", default="manifests/synthetic-demo.yaml")
    ap.add_argument("--cache-root", default=None)
    ap.add_argument("--min-area", type=int, default=3000)
    args = ap.parse_args()
    reg = Registry.from_entry_points()
    man = load_manifest(args.manifest, reg, args.cache_root)
    run(man, reg, ["synth"], echo=lambda _: None)
    root = resolve(man, reg, ["synth"])["synth"].entry.path
    dis = DisFlow("medium")
    scores: dict[tuple[str, str], list] = {}
    t0 = time.perf_counter()
    n = 0
    for cur, nxt, gt, obj, moving in frames(root):
        n += 1
        for source, flow in (("exact GT", gt), ("DIS", dis(cur, nxt))):
            for mode in ("paper", "residual"):
                lab = segment_motion(flow, mode=mode, min_area=args.min_area)
                s = scores.setdefault((source, mode), [[], []])
                s[0] += object_ious(lab, obj, moving, args.min_area)
                s[1].append(static_kept(lab, obj, moving))
    print(f"machine: {platform.processor() or platform.machine()}, {n} frames of {root}, "
          f"min_area {args.min_area} (scaled), {time.perf_counter() - t0:.1f} s")
    print(f"{'flow':<10} {'mode':<9} {'cars':>5} {'mean IoU':>9} {'IoU>=0.6':>9} {'static kept':>12}")
    for (source, mode), (ious, kept) in scores.items():
        ious_a = np.array(ious)
        print(f"{source:<10} {mode:<9} {len(ious):>5} {ious_a.mean():>9.3f} {(ious_a >= 0.6).mean():>9.1%} "
              f"{np.mean(kept):>12.3f}")


if __name__ == "__main__":
    main()
