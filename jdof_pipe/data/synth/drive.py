"""One drive of the synthetic world: the ego trajectory, the street layout and the traffic, sampled
in that order from one RNG (the order is part of the world: changing it changes every drive).

``scene`` owns the data types and the layout; ``traffic`` samples the cars in a layout; this module
composes them (so neither of those imports the other's caller).
"""

from __future__ import annotations

import numpy as np

from jdof_pipe.data.synth.camera import EgoMotion, intrinsics
from jdof_pipe.data.synth.road import Road
from jdof_pipe.data.synth.scene import LANE_CENTRE, Scene, SceneConfig, sample_layout
from jdof_pipe.data.synth.traffic import sample_cars


def sample_scene(rng: np.random.Generator, cfg: SceneConfig, frames: int, hood: bool = False) -> Scene:
    """Sample one drive of ``frames`` frames (``hood``: add the ego car's bonnet, as in Cityscapes)."""
    times = np.arange(frames, dtype=np.float64) / cfg.fps
    duration = float(times[-1]) if frames > 1 else 0.0
    straight = rng.uniform() < 1.0 / 3.0
    k = 0.0 if straight else float(rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 1.0) * cfg.max_curvature)
    ego = EgoMotion.sample(rng, cfg.ego_speed, duration, LANE_CENTRE, cfg.camera_height)
    s_end = float(ego.s(duration))
    road = Road(curvature=k, s_ref=0.5 * s_end)
    ahead = s_end + float(rng.uniform(*cfg.crossing_ahead)) if cfg.crossing > 0 else None
    layout = sample_layout(rng, road, -30.0, s_end + 150.0, ahead)
    cam_to_world = ego.cam_to_world(road, times)
    cars = sample_cars(rng, layout, ego, times, cfg, cam_to_world if hood else None)
    K = intrinsics(cfg.width, cfg.height, cfg.intrinsics)
    return Scene(layout, cars, cam_to_world, K, cfg.width, cfg.height, times)
