"""``segment_motion(mode="residual")``: remove the ego-motion, then segment what it cannot explain.

The dominant motion is fitted with :func:`.egomotion.fit_egomotion` (RANSAC essential matrix on a
grid of the mean-filtered flow). For every pixel the flow's end point ``x'`` is compared with the
set of positions a *static* point could reach, the half line ``h + beta * g, beta >= 0`` (see
:mod:`.egomotion`): the residual is the distance from ``x'`` to that half line, i.e. the distance
to the epipolar line when ``x'`` moves away from the focus of expansion, and ``|x' - h|`` when it
moves towards it, which no static point in front of the camera can do. So it sees

* objects crossing the epipolar lines (crossing or turning cars, pedestrians crossing), and
* objects moving towards the focus of expansion: cars that overtake or drive away faster than the
  camera, the common case on a road,

and it cannot see motion along the epipolar lines that looks like a static point at some other
depth (oncoming cars, cars slower than the camera in the same direction): no two-frame flow method
without depth can. Static depth edges (poles, trees) leave no residual, unlike ``paper`` mode.

The residual is computed on the labelling grid from the flow itself (block means: 2x2 at the
paper's size, per pixel below about 900 px width; not the mean-filtered flow, whose 15-px kernel
would smear a moving object's residual over its surroundings). A pixel is moving when its
residual exceeds both ``threshold`` px and ``ratio`` times its parallax ``|x' - h|``: flow errors grow with the displacement (near road, low texture), and the
relative test asks for a direction at least ``asin(ratio)`` off the epipolar line (24 degrees for
0.4) or a motion towards the focus of expansion (ratio 1). The decisions become regions as in
:mod:`.moving`: a 5x5 majority vote, closing, 8-connected moving and static components, regions
under the minimum area dropped into their neighbours, every static component label 0 (one rigid
motion, connected or not) and the moving ones 1..k by decreasing area.
"""

from __future__ import annotations

import numpy as np

from jdof_pipe.segmentation.egomotion import EgoMotion, fit_egomotion, guess_intrinsics
from jdof_pipe.segmentation.moving import grid_mean, moving_labels
from jdof_pipe.segmentation.smooth import smooth_flow

THRESHOLD, RATIO = 1.0, 0.4   # a pixel moves when its residual exceeds both (px; x its parallax)


def static_positions(flow: np.ndarray, ego: EgoMotion, offset: float = 0.0,
                     scale: float = 1.0) -> tuple[np.ndarray, ...]:
    """Each flow end point against the half line of the positions static points can reach.

    flow: ``(h, w, 2)`` float32 sampled at pixels ``x = offset + scale * j``, ``y = offset + scale * i``
    of the image ``ego`` was fitted on (flow in that image's px). Returns ``(ax, ay, gx, gy, beta,
    den)``, each ``(h, w)`` float32: ``a = x' - h`` (the flow left after removing the rotation), the
    half line's direction ``g``, the static point's ``beta = 1 / Z'`` (>= 0, units of ``|t| = 1``;
    the end point's projection onto the half line) and ``den = (R K^-1 x)_z`` (so a static point's
    depth in frame t is ``Z = (1 / beta - t_z) / den``).
    """
    h, w = flow.shape[:2]
    xs = (offset + scale * np.arange(w, dtype=np.float32))[None, :]
    ys = (offset + scale * np.arange(h, dtype=np.float32))[:, None]
    Hinf = (ego.K @ ego.R @ np.linalg.inv(ego.K)).astype(np.float32)
    den = Hinf[2, 0] * xs + Hinf[2, 1] * ys + Hinf[2, 2]
    hx = (Hinf[0, 0] * xs + Hinf[0, 1] * ys + Hinf[0, 2]) / den
    hy = (Hinf[1, 0] * xs + Hinf[1, 1] * ys + Hinf[1, 2]) / den
    ax = xs + flow[..., 0] - hx
    ay = ys + flow[..., 1] - hy
    kt = (ego.K @ ego.t).astype(np.float32)
    tz = np.float32(ego.t[2])
    gx = kt[0] - tz * hx
    gy = kt[1] - tz * hy
    gg = gx * gx + gy * gy
    beta = (ax * gx + ay * gy) / np.maximum(gg, np.float32(1e-12))
    beta = np.maximum(beta, np.float32(0.0))  # static points only move away from h along g
    return ax, ay, gx, gy, beta, np.broadcast_to(den, beta.shape)


def residual_field(flow: np.ndarray, ego: EgoMotion, offset: float = 0.0,
                   scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Distance (px) from each flow end point to the positions static points can reach.

    flow: ``(h, w, 2)`` float32, sampled as in :func:`static_positions`. Returns ``(residual,
    parallax)``, both ``(h, w)`` float32: the distance, and ``|x' - h|``, the flow left after
    removing the rotation (the residual never exceeds it).
    """
    ax, ay, gx, gy, beta, _ = static_positions(flow, ego, offset, scale)
    rx = ax - beta * gx
    ry = ay - beta * gy
    return np.sqrt(rx * rx + ry * ry), np.sqrt(ax * ax + ay * ay)


def segment_residual(flow: np.ndarray, min_area: float, K: np.ndarray | None = None,
                     kernels: tuple[int, ...] = (3, 5, 9), threshold: float = THRESHOLD, ratio: float = RATIO,
                     bridge: float = 8.0, block: int = 2) -> np.ndarray:
    """Residual-mode labels for ``flow`` ``(H, W, 2)`` float32 -> ``(H, W)`` uint8 (module docstring).

    min_area in px of this image; K ``(3, 3)`` or None (:func:`.egomotion.guess_intrinsics`);
    kernels, bridge and block in px of this image (``segment_motion`` passes them already scaled).
    """
    h, w = flow.shape[:2]
    K = guess_intrinsics(h, w) if K is None else np.asarray(K, np.float64)
    smoothed = smooth_flow(flow, kernels)
    ego = fit_egomotion(smoothed, K)
    res, parallax = residual_field(grid_mean(flow, block), ego, offset=(block - 1) / 2.0, scale=float(block))
    moving = (res > threshold) & (res > np.float32(ratio) * parallax)
    return moving_labels(moving, min_area, bridge, block, (h, w))
