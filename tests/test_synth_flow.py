"""Synthetic world GT flow: photometric consistency, the occlusion mask, moving vs static cars."""

from __future__ import annotations

import numpy as np
import pytest

from jdof_pipe.data.synth.drive import sample_scene
from jdof_pipe.data.synth.flow import gt_flow
from jdof_pipe.data.synth.render import render
from stages.synth import STAGE, scene_config


def _scene(seed: int, frames: int = 3, **params):
    p = STAGE.defaults() | params
    return sample_scene(np.random.default_rng(seed), scene_config(p), frames)


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Sample ``img (H, W, C)`` at float pixel coordinates (edge-clamped), by hand."""
    h, w = img.shape[:2]
    x = np.clip(x, 0.0, w - 1.0)
    y = np.clip(y, 0.0, h - 1.0)
    x0 = np.minimum(np.floor(x).astype(int), w - 2)
    y0 = np.minimum(np.floor(y).astype(int), h - 2)
    ax, ay = (x - x0)[..., None], (y - y0)[..., None]
    f = img.astype(np.float64)
    top = f[y0, x0] * (1 - ax) + f[y0, x0 + 1] * ax
    bot = f[y0 + 1, x0] * (1 - ax) + f[y0 + 1, x0 + 1] * ax
    return top * (1 - ay) + bot * ay


def _rigid_flow(depth: np.ndarray, T: np.ndarray, K: np.ndarray) -> np.ndarray:
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    d = np.where(np.isfinite(depth), depth, 1.0)
    X = np.stack([(u - K[0, 2]) / K[0, 0] * d, (v - K[1, 2]) / K[1, 1] * d, d], axis=-1)
    Y = X @ T[:3, :3].T + T[:3, 3]
    return np.stack([K[0, 0] * Y[..., 0] / Y[..., 2] + K[0, 2] - u, K[1, 1] * Y[..., 1] / Y[..., 2] + K[1, 2] - v], -1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_warping_frame_t1_by_gt_flow_reproduces_frame_t(seed: int) -> None:
    scene = _scene(seed, frames=6)
    i = 3
    f0, f1 = render(scene, i), render(scene, i + 1)
    gt = gt_flow(scene, i, f0)
    h, w = f0.depth.shape
    v, u = np.mgrid[0:h, 0:w]
    warped = _bilinear(f1.rgb, u + gt.flow[..., 0], v + gt.flow[..., 1])
    err = np.abs(warped - f0.rgb).mean(axis=-1)
    vis = gt.visible & ~gt.sky
    occluded = gt.in_view & ~gt.visible
    assert vis.mean() > 0.5
    # texture interpolation error only (8-bit levels): tiny in the median, small on average
    assert np.median(err[vis]) < 1.0
    assert err[vis].mean() < 6.0
    # the same warp with a 1 px error in the flow is far worse: the texture has gradient
    shifted = _bilinear(f1.rgb, u + gt.flow[..., 0] + 1.0, v + gt.flow[..., 1])
    assert np.abs(shifted - f0.rgb).mean(axis=-1)[vis].mean() > 2.0 * err[vis].mean()
    # occluded pixels (in view but hidden in t+1) do not match: the mask means something
    if occluded.sum() > 20:
        assert err[occluded].mean() > 4.0 * err[vis].mean()


def test_moving_cars_flow_differs_from_ego_flow_parked_cars_do_not() -> None:
    scene = _scene(7, frames=4, parked_cars=8, lead_cars=1, oncoming_cars=2, crossing_cars=1)
    i = 1
    f0 = render(scene, i)
    gt = gt_flow(scene, i, f0)
    T = np.linalg.inv(scene.cam_to_world[i + 1]) @ scene.cam_to_world[i]
    rigid = _rigid_flow(f0.depth, T, scene.K)
    diff = np.linalg.norm(gt.flow - rigid, axis=-1)
    ids = f0.obj.astype(int)
    moving = np.isin(ids, np.flatnonzero(scene.cars.moving) + 1) & gt.in_view
    parked = np.isin(ids, np.flatnonzero(~scene.cars.moving) + 1) & gt.in_view
    assert moving.sum() > 100 and parked.sum() > 100
    assert np.median(diff[moving]) > 0.5
    assert diff[parked].max() < 1e-6
    for n in np.unique(ids[moving]):  # each moving car is one rigid motion, not the ego's
        assert diff[(ids == n) & gt.in_view].mean() > 0.1
