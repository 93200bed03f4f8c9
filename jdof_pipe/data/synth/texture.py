"""Shading: each hit's surface coordinates and pixel footprint, then its surface's texture.

The footprint of a pixel on a locally planar surface with normal ``n`` along a surface axis ``a``
(all in the world; ``D`` the ray with camera z = 1, ``z`` the depth, ``ex, ey`` the camera axes):
``w_a = z/fx |a.ex - (a.D)(n.ex)/(n.D)| + z/fy |a.ey - (a.D)(n.ey)/(n.D)|`` -- the exact derivative
of the surface coordinate with respect to the pixel coordinates, summed over both pixel axes.
It is only used to band-limit texture; colour never depends on the screen position otherwise.
"""

from __future__ import annotations

import numpy as np

from jdof_pipe.data.synth import raycast as rc
from jdof_pipe.data.synth import tex_car, tex_street
from jdof_pipe.data.synth.scene import Cars, Layout
from jdof_pipe.data.synth.vec import dot

UP = np.array([0.0, -1.0, 0.0])


def footprint(z: np.ndarray, dirs: np.ndarray, n: np.ndarray, a: np.ndarray, ex: np.ndarray, ey: np.ndarray,
              fx: float, fy: float) -> np.ndarray:
    """Metres of surface coordinate along ``a`` per pixel (see the module docstring); ``(N,)``."""
    nd = dot(n, dirs)
    nd = np.where(np.abs(nd) < 1e-3, np.where(nd < 0, -1e-3, 1e-3), nd)
    ad = dot(a, dirs)
    return z * (np.abs(dot(a, ex) - ad * dot(n, ex) / nd) / fx + np.abs(dot(a, ey) - ad * dot(n, ey) / nd) / fy)


def _isotropic(z: np.ndarray, dirs: np.ndarray, n: np.ndarray, f: float) -> np.ndarray:
    cos = np.abs(dot(n, dirs)) / np.linalg.norm(dirs, axis=1)
    return z / f / np.maximum(cos, 0.2)


def shade(layout: Layout, cars: Cars, car_poses: np.ndarray, cam_to_world: np.ndarray, K: np.ndarray,
          hits: rc.Hits, dirs: np.ndarray, sky_seed: int) -> np.ndarray:
    """Linear RGB ``(N, 3)`` float32 of every ray's hit (``dirs (N, 3)`` as cast)."""
    out = np.zeros((len(hits.t), 3), dtype=np.float32)
    o = cam_to_world[:3, 3]
    ex, ey = cam_to_world[:3, 0], cam_to_world[:3, 1]
    fx, fy = float(K[0, 0]), float(K[1, 1])
    road = layout.road

    groups = hits.groups()
    empty = np.zeros(0, dtype=np.int64)

    def pts(idx: np.ndarray) -> np.ndarray:
        return o + hits.t[idx, None] * dirs[idx]

    idx = groups.get((rc.SKY, 0), empty)
    out[idx] = tex_street.sky(dirs[idx], sky_seed)
    idx = groups.get((rc.GROUND, 0), empty)
    if idx.size:
        p, z, dv = pts(idx), hits.t[idx], dirs[idx]
        s, d = road.to_road(p[:, 0], p[:, 2])
        ws = footprint(z, dv, UP, road.tangent(s), ex, ey, fx, fy)
        wd = footprint(z, dv, UP, road.normal(s), ex, ey, fx, fy)
        out[idx] = tex_street.road(s, d, ws, wd, layout)
    for j, wall in enumerate(layout.walls):
        idx = groups.get((rc.WALL, j), empty)
        if not idx.size:
            continue
        p, z, dv = pts(idx), hits.t[idx], dirs[idx]
        a, s, _ = rc.wall_coords(wall, road, p)
        if wall.axis == "d":
            n, along = road.normal(s), road.tangent(s)
            shade_k = 0.92 if wall.value < 0 else 1.0
        else:
            n, along = road.tangent(np.float64(wall.value)), road.normal(np.float64(wall.value))
            shade_k = 0.8
        wa = footprint(z, dv, n, along, ex, ey, fx, fy)
        wh = footprint(z, dv, n, -UP, ex, ey, fx, fy)
        out[idx] = tex_street.facade(a, -p[:, 1], wa, wh, wall.seed, shade_k)
    for kind, items in ((rc.POLE, layout.poles), (rc.TRUNK, layout.trunks)):
        for j, (x, zc, _, _) in enumerate(items):
            idx = groups.get((kind, j), empty)
            if idx.size:
                p = pts(idx) - np.array([x, 0.0, zc])
                n = p * np.array([1.0, 0.0, 1.0])
                n /= np.linalg.norm(n, axis=1, keepdims=True)
                w = _isotropic(hits.t[idx], dirs[idx], n, min(fx, fy))
                seed = layout.seed + 7919 * (j + 1)
                out[idx] = tex_street.pole(p, w, seed) if kind == rc.POLE else tex_street.trunk(p, w, seed)
    for j, (x, y, zc, r) in enumerate(layout.crowns):
        idx = groups.get((rc.CROWN, j), empty)
        if idx.size:
            p = pts(idx) - np.array([x, y, zc])
            n = p / r
            out[idx] = tex_street.crown(p, n, _isotropic(hits.t[idx], dirs[idx], n, min(fx, fy)),
                                        layout.seed + 104729 * (j + 1))
    idx = np.flatnonzero((hits.kind == rc.BODY) | (hits.kind == rc.CABIN))
    if idx.size:
        car = hits.index[idx]
        poses = car_poses[car]
        rot = poses[:, :3, :3]
        q = np.einsum("nji,nj->ni", rot, pts(idx) - poses[:, :3, 3])
        face = hits.face[idx].astype(np.int64)
        n_l, a1_l, a2_l = tex_car.face_axes(face)
        n, a1, a2 = (np.einsum("nij,nj->ni", rot, v) for v in (n_l, a1_l, a2_l))
        z, dv = hits.t[idx], dirs[idx]
        w1 = footprint(z, dv, n, a1, ex, ey, fx, fy)
        w2 = footprint(z, dv, n, a2, ex, ey, fx, fy)
        out[idx] = tex_car.car(q, face, hits.kind[idx] == rc.CABIN, w1, w2, cars.colors[car],
                               cars.seeds[car], cars.boxes[car])
    return out
