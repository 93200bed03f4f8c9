"""Motion segmentation speed at 352 x 1216 on one core: ``segment_motion`` vs a naive cv2 pipeline.

Prints ms/frame (median and minimum over ``--repeats`` calls, single thread:
``cv2.setNumThreads(1)``) for

  (a) ``segment_motion(flow)`` (paper mode), and its stages (smooth, edges, labelling);
  (b) a naive cv2 pipeline: ``cv2.blur`` x3 (3, 5, 9), ``cv2.Sobel`` x/y, the same max-abs
      threshold in plain cv2 calls, ``cv2.connectedComponentsWithStats`` (it neither fills, drops
      nor sorts regions);
  (c) the memory floor of each: the bytes their full-resolution passes read and write, divided by
      the copy bandwidth of a large ``np.copyto`` (read + write bytes per second);

with the ratios, the CPU model, and ``segment_motion(mode="residual")`` for reference. Target:
(a) <= 5 ms. The flow is DIS (medium) of KITTI raw drive 0013 frames 1 -> 2 when
``$JDOF_REAL_DATA`` is set, else a synthetic expanding field with three moving boxes and noise.
Usage: ``PYTHONPATH=. python benchmarks/segment.py [--repeats 200]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path
from typing import Callable

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from _machine import cpu_model  # benchmarks/ is on sys.path when run as a script
from jdof_pipe.segmentation import segment_motion  # noqa: E402
from jdof_pipe.segmentation.edges import core_mask  # noqa: E402
from jdof_pipe.segmentation.regions import label_regions  # noqa: E402
from jdof_pipe.segmentation.segment import effective_min_area  # noqa: E402
from jdof_pipe.segmentation.smooth import smooth_flow  # noqa: E402
from jdof_pipe.segmentation.workspace import workspace  # noqa: E402

H, W = 352, 1216
DRIVE = "kitti_raw/2011_09_26/2011_09_26_drive_0013_sync/image_02/data"


def load_flow() -> tuple[np.ndarray, str]:
    """(H, W, 2) float32 flow and a description of where it came from."""
    root = os.environ.get("JDOF_REAL_DATA")
    if root and (Path(root) / DRIVE / "0000000001.png").is_file():
        imgs = [cv2.imread(str(Path(root) / DRIVE / f"000000000{i}.png"), cv2.IMREAD_GRAYSCALE)
                for i in (1, 2)]
        x0 = (imgs[0].shape[1] - W) // 2
        a, b = (np.ascontiguousarray(im[-H:, x0:x0 + W]) for im in imgs)
        flow = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM).calc(a, b, None)
        return flow, "DIS flow, KITTI drive 0013 frames 1->2"
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float32)
    flow = np.dstack([(xs - W / 2) * 0.03, (ys - H / 3) * 0.03])
    for y0, x0, dx in ((180, 850, -12.0), (190, 200, 20.0), (150, 600, 6.0)):
        flow[y0:y0 + 120, x0:x0 + 180, 0] += dx
    flow += np.random.default_rng(0).normal(0, 0.5, flow.shape).astype(np.float32)
    return flow.astype(np.float32), "synthetic: expanding field + 3 moving boxes + noise 0.5 px"


def naive(flow: np.ndarray) -> np.ndarray:
    """The straightforward cv2 version (same edge rule): three blurs, Sobel, max-abs threshold,
    connected components; fresh arrays for every step."""
    s = cv2.blur(cv2.blur(cv2.blur(flow, (3, 3)), (5, 5)), (9, 9))
    gx = cv2.Sobel(s, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8)
    gy = cv2.Sobel(s, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8)
    both = cv2.max(cv2.absdiff(gx, (0.0, 0.0, 0.0, 0.0)), cv2.absdiff(gy, (0.0, 0.0, 0.0, 0.0)))
    u, v = cv2.split(both)
    core = cv2.compare(cv2.max(u, v), 0.5, cv2.CMP_LT)
    return cv2.connectedComponentsWithStats(core, connectivity=8)[1]


def timed(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """(median, minimum) wall time of ``fn()`` in ms after two warm-up calls; on a shared machine
    the minimum is the better estimate of the uncontended cost."""
    fn()
    fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)) * 1e3, float(np.min(ts)) * 1e3


def copy_bandwidth(nbytes: int, repeats: int = 5) -> float:
    """Bytes read + written per second by ``np.copyto`` of an ``nbytes`` buffer (best of repeats)."""
    src = np.ones(nbytes, np.uint8)
    dst = np.ones(nbytes, np.uint8)
    best = min(_once(lambda: np.copyto(dst, src)) for _ in range(repeats))
    return 2 * nbytes / best


def _once(fn: Callable[[], object]) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def passes_mine() -> list[tuple[str, int]]:
    """Bytes (read + written) of segment_motion's full-resolution passes."""
    f, b = H * W * 2 * 4, H * W  # a 2-channel float32 image, a uint8 mask
    return [("finite check (sum)", f), ("smooth: one 15-tap separable pass", 2 * f),
            ("Sobel x", 2 * f), ("|d/dx| -> bytes", f + 2 * b), ("Sobel y", 2 * f),
            ("|d/dy| -> bytes", f + 2 * b), ("or", 6 * b), ("and bit 7", 6 * b), ("compare", 3 * b),
            ("2x2 min-pool (reads)", b), ("labels 2x up", b + b // 4)]


def passes_naive() -> list[tuple[str, int]]:
    f, b = H * W * 2 * 4, H * W
    return [("blur 3", 2 * f), ("blur 5", 2 * f), ("blur 9", 2 * f), ("Sobel x", 2 * f), ("Sobel y", 2 * f),
            ("absdiff x, y", 4 * f), ("max", 3 * f), ("split", 2 * f), ("max u, v", 3 * f // 2),
            ("compare", 2 * b + b), ("connected components (int32 out)", b + 4 * b)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=200)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    flow, source = load_flow()
    ws = workspace(H, W)
    smoothed = smooth_flow(flow)
    core = core_mask(smoothed, 0.5).copy()
    area = effective_min_area(flow.shape)

    t_mine = timed(lambda: segment_motion(flow), args.repeats)
    t_smooth = timed(lambda: smooth_flow(flow, out=ws.smoothed), args.repeats)
    t_edges = timed(lambda: core_mask(smoothed, 0.5, ws), args.repeats)
    t_label = timed(lambda: label_regions(core, area), args.repeats)
    t_naive = timed(lambda: naive(flow), args.repeats)
    t_resid = timed(lambda: segment_motion(flow, mode="residual"), max(5, args.repeats // 20))

    bw = copy_bandwidth(256 << 20, repeats=10)
    bw_ws = copy_bandwidth(H * W * 8, repeats=50)
    bytes_mine = sum(n for _, n in passes_mine())
    bytes_naive = sum(n for _, n in passes_naive())
    floor_mine, floor_naive = bytes_mine / bw * 1e3, bytes_naive / bw * 1e3
    labels = segment_motion(flow)

    print(f"machine: {cpu_model()} ({platform.machine()}), cv2 {cv2.__version__}, numpy {np.__version__}, "
          "1 thread")
    print(f"input:   {H}x{W} {source}; {int(labels.max()) + 1} regions")
    print(f"copy bandwidth (np.copyto, read+write): 256 MB {bw / 1e9:.1f} GB/s, "
          f"{H * W * 8 / 1e6:.1f} MB {bw_ws / 1e9:.1f} GB/s")
    print()
    print(f"{'pipeline':<42}{'median ms':>10}{'min ms':>8}{'floor ms':>10}{'MB moved':>10}{'min/floor':>10}")
    rows = [("segment_motion (paper)", t_mine, floor_mine, bytes_mine),
            ("  smooth (mean filters 3, 5, 9)", t_smooth, None, None),
            ("  edges (Sobel, threshold)", t_edges, None, None),
            ("  regions (fill, components, area, sort)", t_label, None, None),
            ("naive cv2 (blur x3, Sobel, thr, CC)", t_naive, floor_naive, bytes_naive),
            ("segment_motion (residual), reference", t_resid, None, None)]
    for name, (med, best), floor, nbytes in rows:
        extra = f"{floor:>10.2f}{nbytes / 1e6:>10.1f}{best / floor:>10.2f}" if floor else ""
        print(f"{name:<42}{med:>10.2f}{best:>8.2f}{extra}")
    print()
    verdict = "met" if t_mine[0] <= 5 else "MISSED"
    print(f"speed-up over naive (median): {t_naive[0] / t_mine[0]:.2f}x; "
          f"target <= 5 ms (median): {verdict}")
    print("floor = full-resolution passes' bytes / large-copy bandwidth; the labelling grid "
          f"({H // 2}x{W // 2} uint8, ~107 kB) stays in L2 and is not counted")


if __name__ == "__main__":
    main()
