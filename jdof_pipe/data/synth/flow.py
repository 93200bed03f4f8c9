"""Exact optical flow t -> t+1 with an occlusion-aware valid mask.

Each pixel's surface point is moved with its surface (static world: not at all; car ``n``: by
``pose_{t+1} inv(pose_t)``), expressed in camera t+1 and projected. Sky is at infinity: its
direction is rotated only. Visibility is exact, not a depth-map comparison: a ray is cast from
camera t+1 through the (sub-pixel) landing point, and the point is visible iff that ray's first
hit is the point itself (same depth up to float round-off).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jdof_pipe.data.synth import raycast as rc
from jdof_pipe.data.synth.render import Frame
from jdof_pipe.data.synth.scene import Scene
from jdof_pipe.data.synth.vec import rotate

REL_TOL = 1e-6
ABS_TOL = 1e-6


@dataclass
class FlowGT:
    """``flow (H, W, 2)`` float64 px (u, v); ``in_view (H, W)``: lands in front of camera t+1 and
    inside the image (KITTI "occ": occluded pixels included); ``visible (H, W)``: also not occluded
    in t+1 (KITTI "noc"); ``sky (H, W)``: the pixel is sky (flow from rotation alone)."""

    flow: np.ndarray
    in_view: np.ndarray
    visible: np.ndarray
    sky: np.ndarray


def moved_points(scene: Scene, i: int, frame: Frame) -> np.ndarray:
    """World positions ``(N, 3)`` at time ``i + 1`` of frame ``i``'s hit points (nan for sky)."""
    hits, p = frame.hits, frame.points.copy()
    is_car = (hits.kind == rc.BODY) | (hits.kind == rc.CABIN)
    for n in np.unique(hits.index[is_car]):
        m = is_car & (hits.index == n)
        a = scene.cars.poses[i + 1, n] @ np.linalg.inv(scene.cars.poses[i, n])
        p[m] = rotate(p[m], a[:3, :3]) + a[:3, 3]
    return p


def gt_flow(scene: Scene, i: int, frame: Frame) -> FlowGT:
    """Flow from frame ``i`` (already rendered as ``frame``) to frame ``i + 1``."""
    h, w = scene.height, scene.width
    K = scene.K
    u, v = rc.grid_pixels(w, h)
    cam1 = scene.cam_to_world[i + 1]
    sky = ~np.isfinite(frame.hits.t)
    x = rotate(moved_points(scene, i, frame) - cam1[:3, 3], cam1[:3, :3].T)
    if sky.any():
        dirs0 = rc.ray_directions(scene.cam_to_world[i], K, u[sky], v[sky])
        x[sky] = rotate(dirs0, cam1[:3, :3].T)
    z = x[:, 2]
    front = z > 1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        u1 = np.where(front, K[0, 0] * x[:, 0] / z + K[0, 2], np.nan)
        v1 = np.where(front, K[1, 1] * x[:, 1] / z + K[1, 2], np.nan)
    in_view = front & (u1 >= -0.5) & (u1 < w - 0.5) & (v1 >= -0.5) & (v1 < h - 0.5)
    idx = np.flatnonzero(in_view)
    hits1 = rc.cast(scene.layout, scene.cars, scene.cars.poses[i + 1], cam1, K, u1[idx], v1[idx])
    t1 = hits1.t
    same = np.where(sky[idx], ~np.isfinite(t1), np.abs(t1 - z[idx]) <= REL_TOL * z[idx] + ABS_TOL)
    visible = np.zeros(h * w, dtype=bool)
    visible[idx[same]] = True
    flow = np.stack([u1 - u, v1 - v], axis=1)
    flow[~front] = 0.0
    return FlowGT(flow=flow.reshape(h, w, 2), in_view=in_view.reshape(h, w), visible=visible.reshape(h, w),
                  sky=sky.reshape(h, w))
