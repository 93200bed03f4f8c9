"""Exact ray casting against the scene's analytic surfaces.

Rays go through pixel coordinates ``(u, v)`` with direction ``D = R K^-1 [u, v, 1]`` in the world
(camera z component 1), so the ray parameter ``t`` of a hit IS its depth (camera z). Surfaces:
the ground plane, walls (road-coordinate surfaces ``d = c``: circles or lines; ``s = c``: radial
planes), poles and trunks (vertical cylinders), tree crowns (spheres) and car boxes (slab test in
car coordinates). The nearest hit wins; ``t = inf`` is sky. All geometry is float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jdof_pipe.data.synth import buildings
from jdof_pipe.data.synth.cull import Culler, box_corners
from jdof_pipe.data.synth.road import Road
from jdof_pipe.data.synth.scene import Cars, Layout, Wall
from jdof_pipe.data.synth.vec import dot, rotate

SKY, GROUND, WALL, POLE, TRUNK, CROWN, BODY, CABIN = range(8)
EPS = 1e-6


@dataclass
class Hits:
    """Per ray ``(N,)``: depth ``t`` (inf = sky), surface ``kind``, ``index`` within the kind (wall,
    pole, tree or car number) and, for car boxes, the entered ``face`` (``2 * axis + (0: lo, 1: hi)``)."""

    t: np.ndarray
    kind: np.ndarray
    index: np.ndarray
    face: np.ndarray

    @staticmethod
    def empty(n: int) -> "Hits":
        return Hits(np.full(n, np.inf), np.zeros(n, np.int8), np.zeros(n, np.int32), np.zeros(n, np.int8))

    def groups(self) -> dict[tuple[int, int], np.ndarray]:
        """Ray indices per ``(kind, index)`` surface, each ascending."""
        key = self.kind.astype(np.int64) << 32 | self.index.astype(np.int64)
        order = np.argsort(key, kind="stable")
        uniq, starts = np.unique(key[order], return_index=True)
        bounds = list(starts[1:]) + [len(order)]
        return {(int(k >> 32), int(k & 0xFFFFFFFF)): order[a:b] for k, a, b in zip(uniq, starts, bounds)}

    def take(self, idx: np.ndarray | None, t: np.ndarray, kind: int, index: int,
             face: np.ndarray | int = 0) -> None:
        """Keep candidate depths ``t`` (aligned with ``idx``; None = all rays) where nearer."""
        idx = np.arange(len(self.t)) if idx is None else idx
        better = t < self.t[idx]
        sel = idx[better]
        self.t[sel] = t[better]
        self.kind[sel] = kind
        self.index[sel] = index
        self.face[sel] = face[better] if isinstance(face, np.ndarray) else face


def ray_directions(cam_to_world: np.ndarray, K: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """World directions ``(N, 3)`` through pixels ``(u, v)``, scaled so their camera z is 1."""
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=1)
    return rotate(d, cam_to_world[:3, :3])


def wall_coords(wall: Wall, road: Road, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wall coordinate ``a`` (m along it), road ``s`` and ``d`` of points ``p (N, 3)`` on it."""
    s, d = road.to_road(p[:, 0], p[:, 2])
    if wall.axis == "d":
        a = wall.along0 + s * (1.0 - road.curvature * wall.value)
    else:
        a = wall.along0 + np.abs(d) - min(abs(wall.lo), abs(wall.hi))
    return a, s, d


def _wall_roots(wall: Wall, road: Road, o: np.ndarray, dirs: np.ndarray) -> list[np.ndarray]:
    if wall.axis == "s":
        n = road.tangent(np.float64(wall.value))
        x0, z0 = road.to_world(np.float64(wall.value), np.float64(0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            return [((x0 - o[0]) * n[0] + (z0 - o[2]) * n[2]) / dot(dirs, n)]
    if road.straight:
        with np.errstate(divide="ignore", invalid="ignore"):
            return [(wall.value - o[0]) / dirs[:, 0]]
    k = road.curvature
    cx = 1.0 / k
    rho = abs(cx - wall.value)
    ox, oz = o[0] - cx, o[2]
    dx, dz = dirs[:, 0], dirs[:, 2]
    a = dx * dx + dz * dz
    b = 2.0 * (dx * ox + dz * oz)
    L = np.hypot(ox, oz)
    c = (L - rho) * (L + rho)
    disc = b * b - 4.0 * a * c
    ok = disc >= 0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    q = -0.5 * (b + np.where(b >= 0, sq, -sq))
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = q / a, c / q
    t1 = np.where(ok, t1, np.inf)
    t2 = np.where(ok, t2, np.inf)
    return [np.minimum(t1, t2), np.maximum(t1, t2)]


def nearest_offset(s: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """``s`` minus the nearest of the sorted positions ``xs (M,)`` (``inf`` when M = 0)."""
    if len(xs) == 0:
        return np.full(np.shape(s), np.inf)
    if len(xs) == 1:
        return s - xs[0]
    j = np.clip(np.searchsorted(xs, s), 1, len(xs) - 1)
    lo, hi = s - xs[j - 1], s - xs[j]
    return np.where(np.abs(lo) < np.abs(hi), lo, hi)


def _wall_valid(wall: Wall, layout: Layout, p: np.ndarray) -> np.ndarray:
    a, s, d = wall_coords(wall, layout.road, p)
    if wall.axis == "d":
        ok = (s >= wall.lo) & (s <= wall.hi)
        if wall.gaps and len(layout.intersections):
            ok &= np.abs(nearest_offset(s, layout.intersections)) >= layout.gap
    else:
        ok = (d >= wall.lo) & (d <= wall.hi) & (np.abs(s - wall.value) < 1.0)
    ok &= p[:, 1] <= 0.0
    idx = np.flatnonzero(ok)
    ok[idx] = -p[idx, 1] <= buildings.height_at(a[idx], wall.seed)
    return ok


def _wall_box(wall: Wall, road: Road) -> np.ndarray | None:
    if not np.isfinite(wall.lo) or not np.isfinite(wall.hi):
        return None
    other = np.linspace(wall.lo, wall.hi, 9)
    val = np.full_like(other, wall.value)
    s, d = (other, val) if wall.axis == "d" else (val, other)
    x, z = road.to_world(s, d)
    pts = [np.stack([x, np.full_like(x, y), z], axis=1) for y in (0.0, -buildings.MAX_HEIGHT)]
    pts = np.concatenate(pts)
    pad = 0.5 + 0.02 * (wall.hi - wall.lo)  # chord sagitta of the 8 sampled arcs, with margin
    return box_corners(pts.min(0) - pad, pts.max(0) + pad)


def _vertical_cylinder(o: np.ndarray, dirs: np.ndarray, x: float, z: float, r: float, h: float) -> np.ndarray:
    ox, oz = o[0] - x, o[2] - z
    dx, dz = dirs[:, 0], dirs[:, 2]
    a = dx * dx + dz * dz
    b = 2.0 * (dx * ox + dz * oz)
    c = ox * ox + oz * oz - r * r
    disc = b * b - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / (2.0 * a)
    y = o[1] + t * dirs[:, 1]
    return np.where((disc >= 0) & (t > EPS) & (y <= 0.0) & (y >= -h), t, np.inf)


def _sphere(o: np.ndarray, dirs: np.ndarray, centre: np.ndarray, r: float) -> np.ndarray:
    oc = o - centre
    a = dot(dirs, dirs)
    b = 2.0 * dot(dirs, oc)
    c = oc @ oc - r * r
    disc = b * b - 4.0 * a * c
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(disc)) / (2.0 * a)
    return np.where((disc >= 0) & (t > EPS), t, np.inf)


def _box(o_l: np.ndarray, d_l: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slab test in box coordinates: entry depth (inf = miss) and entered face per ray."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d_l
        t1 = (lo - o_l) * inv
        t2 = (hi - o_l) * inv
    near = np.fmin(t1, t2)
    far = np.fmax(t1, t2)
    axis = np.argmax(near, axis=1)
    t_near = near[np.arange(len(near)), axis]
    t_far = np.min(far, axis=1)
    side = (d_l[np.arange(len(d_l)), axis] < 0).astype(np.int8)
    hit = (t_near <= t_far) & (t_near > EPS)
    return np.where(hit, t_near, np.inf), (2 * axis + side).astype(np.int8)


def cast(layout: Layout, cars: Cars, car_poses: np.ndarray, cam_to_world: np.ndarray, K: np.ndarray,
         u: np.ndarray, v: np.ndarray, grid: tuple[int, int] | None = None) -> Hits:
    """First hit of each ray through pixels ``u, v (N,)``; ``car_poses (Ncars, 4, 4)`` of this frame;
    ``grid = (H, W)`` when ``u, v`` are the full row-major pixel grid (enables fast culling)."""
    o = cam_to_world[:3, 3]
    dirs = ray_directions(cam_to_world, K, u, v)
    hits = Hits.empty(len(u))
    culler = Culler(cam_to_world, K, u, v, grid)
    with np.errstate(divide="ignore"):
        t = np.where(dirs[:, 1] > 0, -o[1] / dirs[:, 1], np.inf)
    hits.take(None, t, GROUND, 0)
    for j, wall in enumerate(layout.walls):
        box = _wall_box(wall, layout.road)
        idx = None if box is None else culler.select(box)
        if idx is not None and idx.size == 0:
            continue
        sub = dirs if idx is None else dirs[idx]
        best = hits.t if idx is None else hits.t[idx]
        for root in _wall_roots(wall, layout.road, o, sub):
            cand = np.flatnonzero((root > EPS) & (root < best))
            if cand.size:
                ok = _wall_valid(wall, layout, o + root[cand, None] * sub[cand])
                cand = cand[ok]
                hits.take(cand if idx is None else idx[cand], root[cand], WALL, j)
                best = hits.t if idx is None else hits.t[idx]
    for j, (x, z, r, h) in enumerate(layout.poles):
        idx = culler.select(box_corners(np.array([x - r, -h, z - r]), np.array([x + r, 0.0, z + r])))
        if idx is None or idx.size:
            hits.take(idx, _vertical_cylinder(o, dirs if idx is None else dirs[idx], x, z, r, h), POLE, j)
    for j, ((x, z, r, h), (cx, cy, cz, cr)) in enumerate(zip(layout.trunks, layout.crowns)):
        idx = culler.select(box_corners(np.array([x - r, -h, z - r]), np.array([x + r, 0.0, z + r])))
        if idx is None or idx.size:
            hits.take(idx, _vertical_cylinder(o, dirs if idx is None else dirs[idx], x, z, r, h), TRUNK, j)
        c = np.array([cx, cy, cz])
        idx = culler.select(box_corners(c - cr, c + cr))
        if idx is None or idx.size:
            hits.take(idx, _sphere(o, dirs if idx is None else dirs[idx], c, cr), CROWN, j)
    for n in range(len(cars)):
        pose = car_poses[n]
        rot, pos = pose[:3, :3], pose[:3, 3]
        for b, kind in ((0, BODY), (1, CABIN)):
            lo, hi = cars.boxes[n, b]
            if np.any(hi <= lo):
                continue
            idx = culler.select(box_corners(lo, hi, pose))
            if idx is not None and idx.size == 0:
                continue
            sub = dirs if idx is None else dirs[idx]
            t_box, face = _box((o - pos) @ rot, rotate(sub, rot.T), lo, hi)
            hits.take(idx, t_box, kind, n, face)
    return hits


def grid_pixels(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Row-major pixel-centre coordinates ``u, v (H*W,)`` float64."""
    v, u = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij")
    return u.ravel(), v.ravel()
