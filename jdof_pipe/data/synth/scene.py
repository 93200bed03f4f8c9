"""A driving scene: the static street layout, the cars and the ego trajectory, sampled from a seed.

Street cross-section (``d``, metres; mirrored on the left): lanes ``|d| < LANE_EDGE`` (ego drives
at ``+LANE_CENTRE``, oncoming traffic at ``-LANE_CENTRE``), parking lanes up to ``ROAD_HALF``,
then the sidewalk up to the facade at ``|d| = facade``. Intersections open both facades over
``|s - x| < gap``; a side street of length ``side_len`` is closed by two side walls (``s = x +- gap``)
and a back wall. Poles and trees stand on the sidewalks. All heights are negative y (y is down).
A curved street is a ring: road coordinates wrap half a turn (pi / k) away from the drive's middle,
so drives are meant to stay much shorter than that (the stage caps the curvature at 0.05 1/m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jdof_pipe.data.synth.road import Road

LANE_CENTRE = 1.75
LANE_EDGE = 3.5
ROAD_HALF = 5.7


@dataclass(frozen=True)
class SceneConfig:
    """Everything a scene is sampled from (the stage's params; no defaults here)."""

    width: int
    height: int
    intrinsics: tuple[float, float, float, float]
    fps: float
    ego_speed: tuple[float, float]
    car_speed: tuple[float, float]
    crossing_ahead: tuple[float, float]
    parked: int
    oncoming: int
    lead: int
    crossing: int
    max_curvature: float
    camera_height: float


@dataclass(frozen=True)
class Wall:
    """A vertical wall on the road-coordinate surface ``axis = value`` ("d": facade or back wall,
    "s": side-street wall), limited to ``lo <= other coordinate <= hi`` and to its buildings'
    heights; ``gaps``: open at the intersections; texture coordinate along it = ``along0 +`` metres."""

    axis: str
    value: float
    lo: float
    hi: float
    gaps: bool
    seed: int
    along0: float


@dataclass(frozen=True)
class Layout:
    """Static world. ``poles (P, 4)``: x, z, radius, height; ``trunks (T, 4)`` the same;
    ``crowns (T, 4)``: x, y, z, radius of the tree crowns (spheres)."""

    road: Road
    seed: int
    facade: tuple[float, float]   # |d| of the left and right facades
    gap: float
    side_len: float
    intersections: np.ndarray     # (M,) s of the side streets
    walls: tuple[Wall, ...]
    poles: np.ndarray
    trunks: np.ndarray
    crowns: np.ndarray


@dataclass(frozen=True)
class Cars:
    """Rigid cars. ``boxes (N, 2, 2, 3)``: per car a body and a cabin box, each ``[lo, hi]`` corners
    in car coordinates (x right, y down, z forward; origin on the ground; an empty box has lo = hi);
    ``poses (F, N, 4, 4)`` car -> world per frame; ``colors (N, 3)``; ``seeds (N,)``."""

    kinds: tuple[str, ...]
    moving: np.ndarray
    boxes: np.ndarray
    colors: np.ndarray
    seeds: np.ndarray
    poses: np.ndarray

    def __len__(self) -> int:
        return len(self.kinds)


@dataclass(frozen=True)
class Scene:
    """One drive: ``cam_to_world (F, 4, 4)`` of the rendered camera, ``K (3, 3)``, ``times (F,)``."""

    layout: Layout
    cars: Cars
    cam_to_world: np.ndarray
    K: np.ndarray
    width: int
    height: int
    times: np.ndarray

    @property
    def frames(self) -> int:
        return len(self.times)


def _intersections(rng: np.random.Generator, s_lo: float, s_hi: float, ahead: float | None) -> np.ndarray:
    base = ahead if ahead is not None else rng.uniform(s_lo, s_hi)
    xs = [base]
    x = base
    while x > s_lo - 60:
        x -= rng.uniform(60.0, 120.0)
        xs.append(x)
    x = base
    while x < s_hi + 60:
        x += rng.uniform(60.0, 120.0)
        xs.append(x)
    return np.sort(np.array(xs))


def _walls(seed: int, facade: tuple[float, float], xs: np.ndarray, gap: float, side_len: float) -> tuple[Wall, ...]:
    walls = [Wall("d", -facade[0], -np.inf, np.inf, True, seed + 1, 0.0),
             Wall("d", facade[1], -np.inf, np.inf, True, seed + 2, 0.0)]
    for j, x in enumerate(xs):
        for sign, f in ((-1.0, facade[0]), (1.0, facade[1])):
            lo, hi = sorted((sign * f, sign * (f + side_len)))
            wseed = seed + 1000 + 10 * j + (0 if sign < 0 else 5)
            walls.append(Wall("s", float(x - gap), lo, hi, False, wseed, 0.0))
            walls.append(Wall("s", float(x + gap), lo, hi, False, wseed + 1, 0.0))
            walls.append(Wall("d", sign * (f + side_len), float(x - gap), float(x + gap), False, wseed + 2, 0.0))
    return tuple(walls)


def _street_furniture(rng: np.random.Generator, road: Road, facade: tuple[float, float], xs: np.ndarray,
                      gap: float, s_lo: float, s_hi: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    poles, trunks, crowns = [], [], []
    for sign, f in ((-1.0, facade[0]), (1.0, facade[1])):
        s = s_lo + rng.uniform(0.0, 10.0)
        while s < s_hi:
            kind = rng.uniform()
            near_x = np.min(np.abs(xs - s)) < gap + 1.5 if len(xs) else False
            if not near_x and kind < 0.4:
                x, z = road.to_world(s, sign * (ROAD_HALF + 0.45))
                poles.append([x, z, rng.uniform(0.08, 0.14), rng.uniform(4.0, 7.0)])
            elif not near_x and kind < 0.85:
                d = ROAD_HALF + rng.uniform(1.2, 1.8)
                hc = rng.uniform(3.4, 4.8)
                r = min(rng.uniform(1.2, 2.2), f - d - 0.2, hc - 1.7)
                x, z = road.to_world(s, sign * d)
                trunks.append([x, z, rng.uniform(0.12, 0.22), hc])
                crowns.append([x, -hc, z, r])
            s += rng.uniform(8.0, 15.0)
    as_arr = lambda rows: np.array(rows, dtype=np.float64).reshape(-1, 4)  # noqa: E731
    return as_arr(poles), as_arr(trunks), as_arr(crowns)


def sample_layout(rng: np.random.Generator, road: Road, s_lo: float, s_hi: float,
                  crossing_ahead: float | None) -> Layout:
    """The static street over ``[s_lo, s_hi]``; ``crossing_ahead``: s of an intersection to force
    (for crossing traffic), else one is placed at random."""
    seed = int(rng.integers(1, 2**31 - 1))
    facade = (ROAD_HALF + float(rng.uniform(3.5, 5.0)), ROAD_HALF + float(rng.uniform(3.5, 5.0)))
    gap = float(rng.uniform(5.0, 7.0))
    side_len = float(rng.uniform(30.0, 50.0))
    if not road.straight:  # side streets stay well short of the turn centre
        side_len = min(side_len, 0.7 / abs(road.curvature) - max(facade))
    xs = _intersections(rng, s_lo, s_hi, crossing_ahead)
    poles, trunks, crowns = _street_furniture(rng, road, facade, xs, gap, s_lo, s_hi)
    return Layout(road=road, seed=seed, facade=facade, gap=gap, side_len=side_len, intersections=xs,
                  walls=_walls(seed, facade, xs, gap, side_len), poles=poles, trunks=trunks, crowns=crowns)
