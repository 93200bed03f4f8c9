"""Render one frame: colour, exact depth, object ids and the hit points behind them.

One ray per pixel centre (no supersampling: every pixel's colour, depth and flow belong to
exactly one surface point, which keeps the GT exact; texture is band-limited instead, see
``texture``). Optional sensor noise is Gaussian on the 8-bit values, from the caller's RNG.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jdof_pipe.data.synth import raycast as rc
from jdof_pipe.data.synth.scene import Scene
from jdof_pipe.data.synth.texture import shade


@dataclass
class Frame:
    """``rgb (H, W, 3)`` uint8; ``depth (H, W)`` float64 camera z in metres (inf = sky);
    ``obj (H, W)`` uint16 (0 = static world or sky, ``n + 1`` = car ``n``); ``hits`` per pixel
    (row-major) and ``points (H*W, 3)`` world hit points (nan for sky)."""

    rgb: np.ndarray
    depth: np.ndarray
    obj: np.ndarray
    hits: rc.Hits
    points: np.ndarray


def render(scene: Scene, i: int, cam_to_world: np.ndarray | None = None, noise: float = 0.0,
           rng: np.random.Generator | None = None) -> Frame:
    """Frame ``i`` of ``scene`` from its camera (or from ``cam_to_world``, e.g. the right camera)."""
    cam = scene.cam_to_world[i] if cam_to_world is None else cam_to_world
    h, w = scene.height, scene.width
    u, v = rc.grid_pixels(w, h)
    poses = scene.cars.poses[i]
    hits = rc.cast(scene.layout, scene.cars, poses, cam, scene.K, u, v, grid=(h, w))
    dirs = rc.ray_directions(cam, scene.K, u, v)
    color = shade(scene.layout, scene.cars, poses, cam, scene.K, hits, dirs, scene.layout.seed + 17)
    value = color * np.float32(255.0)
    if noise > 0:
        if rng is None:
            raise ValueError("sensor noise needs an rng")
        value = value + rng.normal(0.0, noise, value.shape).astype(np.float32)
    rgb = np.clip(np.round(value), 0, 255).astype(np.uint8).reshape(h, w, 3)
    is_car = (hits.kind == rc.BODY) | (hits.kind == rc.CABIN)
    obj = np.where(is_car, hits.index + 1, 0).astype(np.uint16).reshape(h, w)
    with np.errstate(invalid="ignore"):
        points = cam[:3, 3] + hits.t[:, None] * dirs
    points[~np.isfinite(hits.t)] = np.nan
    return Frame(rgb=rgb, depth=hits.t.reshape(h, w).copy(), obj=obj, hits=hits, points=points)
