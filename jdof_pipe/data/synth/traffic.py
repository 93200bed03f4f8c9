"""Cars and their per-frame poses: parked (static), oncoming, lead and crossing (moving).

Oncoming cars drive the left lane and pass the ego car at a random time; lead cars drive ahead in
the ego lane at the ego speed plus a constant difference (never closer than ``MIN_GAP``); crossing
cars drive through the intersection ahead (``crossing_ahead`` m beyond the ego car's last
position), which the ego car never reaches. Moving cars are
re-sampled (up to ``TRIES`` times) until no two (nor one and the ego car) overlap in any frame.
"""

from __future__ import annotations

import numpy as np

from jdof_pipe.data.synth.camera import EgoMotion
from jdof_pipe.data.synth.scene import LANE_CENTRE, LANE_EDGE, Cars, Layout, SceneConfig

CAR_COLORS = np.array([
    [0.92, 0.92, 0.90], [0.70, 0.71, 0.73], [0.10, 0.10, 0.11], [0.70, 0.08, 0.07],
    [0.12, 0.22, 0.55], [0.32, 0.33, 0.35], [0.80, 0.74, 0.58], [0.15, 0.40, 0.22],
], dtype=np.float32)
MIN_GAP = 7.0
FOOTPRINT = (2.7, 1.15)  # half length, half width (m) of a car's ground rectangle, with a margin
TRIES = 50
PARK_D = LANE_EDGE + 1.1


def car_boxes(rng: np.random.Generator) -> np.ndarray:
    """``(2, 2, 3)`` body and cabin boxes of a random sedan/hatchback (car coordinates)."""
    length, width = rng.uniform(3.8, 4.8), rng.uniform(1.65, 1.9)
    body_top, total = rng.uniform(0.85, 1.05), rng.uniform(1.38, 1.6)
    front, back = rng.uniform(0.9, 1.3), rng.uniform(0.5, 1.0)
    body = [[-width / 2, -body_top, -length / 2], [width / 2, -0.18, length / 2]]
    cabin = [[-width / 2 + 0.1, -total, -length / 2 + back], [width / 2 - 0.1, -body_top, length / 2 - front]]
    return np.array([body, cabin], dtype=np.float64)


def hood_boxes() -> np.ndarray:
    """The ego car's bonnet as a body box (no cabin), in camera coordinates (attached to it)."""
    body = [[-0.95, 0.38, 0.35], [0.95, 1.2, 2.4]]
    return np.array([body, [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]], dtype=np.float64)


def _parked(rng: np.random.Generator, layout: Layout, n: int, s_lo: float, s_hi: float) -> list[np.ndarray]:
    placed: list[tuple[float, float]] = []
    poses = []
    for _ in range(n):
        for _try in range(TRIES):
            s, side = rng.uniform(s_lo, s_hi), float(rng.choice([-1.0, 1.0]))
            near_x = len(layout.intersections) and np.min(np.abs(layout.intersections - s)) < layout.gap + 3.0
            clash = any(side == p_side and abs(s - p_s) < 6.5 for p_s, p_side in placed)
            if not near_x and not clash:
                break
        else:
            continue
        placed.append((s, side))
        yaw = (0.0 if side > 0 else np.pi) + rng.uniform(-0.04, 0.04)
        poses.append(layout.road.frame(s, side * (PARK_D + rng.uniform(-0.15, 0.15)), yaw))
    return poses


def _moving(rng: np.random.Generator, layout: Layout, ego: EgoMotion, times: np.ndarray,
            cfg: SceneConfig) -> list[tuple[str, np.ndarray]]:
    road, T = layout.road, float(times[-1]) if len(times) > 1 else 0.0
    out: list[tuple[str, np.ndarray]] = []
    for _ in range(cfg.oncoming):
        v, t_meet = rng.uniform(*cfg.car_speed), rng.uniform(0.1, 1.4) * max(T, 1.0)
        s_meet, d = float(ego.s(t_meet)), -LANE_CENTRE + rng.uniform(-0.2, 0.2)
        out.append(("oncoming", np.stack([road.frame(s_meet + v * (t_meet - t), d, np.pi) for t in times])))
    for j in range(cfg.lead):
        gap0, dv = rng.uniform(9.0, 22.0) + 10.0 * j, rng.uniform(-0.8, 2.0)
        if gap0 + dv * T < MIN_GAP:
            dv = (MIN_GAP - gap0) / T
        out.append(("lead", np.stack([road.frame(float(ego.s(t)) + gap0 + dv * t, LANE_CENTRE, 0.0)
                                      for t in times])))
    ahead = layout.intersections[layout.intersections > float(ego.s(T)) + layout.gap + 5.0]
    for j in range(cfg.crossing if len(ahead) else 0):
        x, direction = float(ahead[0]), 1.0 if j % 2 == 0 else -1.0
        v, t_c = rng.uniform(*cfg.car_speed), rng.uniform(0.25, 0.75) * T
        s_lane = x - direction * 2.0 + rng.uniform(-0.3, 0.3)
        out.append(("crossing", np.stack([road.frame(s_lane, direction * v * (t - t_c), direction * np.pi / 2)
                                          for t in times])))
    return out


def _footprints(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ground-plane centres ``(F, 2)`` and unit headings ``(F, 2)`` (x, z) of poses ``(F, 4, 4)``."""
    return poses[:, [0, 2], 3], poses[:, [0, 2], 2] / np.linalg.norm(poses[:, [0, 2], 2], axis=1, keepdims=True)


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Do two cars' ground rectangles (``FOOTPRINT`` half-sizes) overlap in any frame? (SAT)"""
    (ca, ha), (cb, hb) = _footprints(a), _footprints(b)
    axes = [ha, ha[:, ::-1] * [1, -1], hb, hb[:, ::-1] * [1, -1]]
    hit = np.ones(len(ca), dtype=bool)
    for ax in axes:
        def radius(h: np.ndarray) -> np.ndarray:
            side = h[:, ::-1] * [1, -1]
            return FOOTPRINT[0] * np.abs((h * ax).sum(1)) + FOOTPRINT[1] * np.abs((side * ax).sum(1))
        hit &= np.abs(((ca - cb) * ax).sum(1)) < radius(ha) + radius(hb)
    return bool(hit.any())


def _separated(tracks: list[np.ndarray], cam: np.ndarray) -> bool:
    """No two moving cars (nor a car and the ego car) overlap in any frame."""
    items = tracks + [cam]
    return not any(_overlap(items[i], items[j]) for i in range(len(items)) for j in range(i + 1, len(items)))


def sample_cars(rng: np.random.Generator, layout: Layout, ego: EgoMotion, times: np.ndarray,
                cfg: SceneConfig, hood_cam: np.ndarray | None = None) -> Cars:
    """Parked and moving cars for a drive; ``hood_cam (F, 4, 4)``: add a bonnet attached to it."""
    s_end = float(ego.s(times[-1]))
    parked = _parked(rng, layout, cfg.parked, -10.0, s_end + 120.0)
    for _ in range(TRIES):
        moving = _moving(rng, layout, ego, times, cfg)
        if _separated([p for _, p in moving], ego.cam_to_world(layout.road, times)):
            break
    kinds = ["parked"] * len(parked) + [k for k, _ in moving]
    poses = [np.repeat(p[None], len(times), axis=0) for p in parked] + [p for _, p in moving]
    boxes = [car_boxes(rng) for _ in kinds]
    colors = CAR_COLORS[rng.integers(0, len(CAR_COLORS), len(kinds))] * rng.uniform(0.85, 1.1, (len(kinds), 1))
    if hood_cam is not None:
        kinds.append("hood")
        poses.append(hood_cam.copy())
        boxes.append(hood_boxes())
        colors = np.concatenate([colors, [[0.16, 0.17, 0.19]]])
    n = len(kinds)
    moving_flags = np.array([k != "parked" for k in kinds], dtype=bool)
    return Cars(
        kinds=tuple(kinds), moving=moving_flags,
        boxes=np.array(boxes, dtype=np.float64).reshape(n, 2, 2, 3),
        colors=np.clip(np.asarray(colors, dtype=np.float32).reshape(n, 3), 0, 1),
        seeds=rng.integers(1, 2**31 - 1, n), poses=np.stack(poses, axis=1) if n else np.zeros((len(times), 0, 4, 4)),
    )
