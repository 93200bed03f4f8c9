"""Synthetic world geometry: road coordinates, exact depth on analytic surfaces, rigid flow."""

from __future__ import annotations

import numpy as np
import pytest

from jdof_pipe.data.synth import raycast as rc
from jdof_pipe.data.synth.drive import sample_scene
from jdof_pipe.data.synth.flow import gt_flow
from jdof_pipe.data.synth.render import render
from jdof_pipe.data.synth.road import Road
from stages.synth import STAGE, scene_config


def _scene(seed: int, frames: int = 4, width: int = 160, height: int = 64, **params):
    p = STAGE.defaults() | {"width": width, "height": height} | params
    return sample_scene(np.random.default_rng(seed), scene_config(p), frames)


def _backproject(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame points ``(H, W, 3)`` of a depth map, by hand."""
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    return np.stack([(u - K[0, 2]) / K[0, 0] * depth, (v - K[1, 2]) / K[1, 1] * depth, depth], axis=-1)


@pytest.mark.parametrize("k", [0.0, 0.01, -0.02])
def test_road_coordinates_round_trip_and_are_metric(k: float) -> None:
    road = Road(curvature=k, s_ref=40.0)
    s = np.linspace(-30.0, 120.0, 31)
    d = np.linspace(-12.0, 12.0, 31)
    x, z = road.to_world(s, d)
    s2, d2 = road.to_road(x, z)
    np.testing.assert_allclose(s2, s, atol=1e-9)
    np.testing.assert_allclose(d2, d, atol=1e-9)
    # the centreline is parametrised by arc length: consecutive points 0.1 m apart along it
    xs, zs = road.to_world(np.arange(0.0, 50.0, 0.1), np.zeros(500))
    np.testing.assert_allclose(np.hypot(np.diff(xs), np.diff(zs)), 0.1, rtol=1e-6)
    # d is the signed distance from the centreline, to the right of the heading
    x1, z1 = road.to_world(np.array([10.0]), np.array([2.0]))
    x0, z0 = road.to_world(np.array([10.0]), np.array([0.0]))
    psi = k * 10.0
    np.testing.assert_allclose([x1[0] - x0[0], z1[0] - z0[0]], [2 * np.cos(psi), -2 * np.sin(psi)], atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_depth_is_exact_on_ground_and_facades(seed: int) -> None:
    scene = _scene(seed, frames=2)
    frame = render(scene, 1)
    cam = scene.cam_to_world[1]
    pts = _backproject(np.where(np.isfinite(frame.depth), frame.depth, 0.0), scene.K).reshape(-1, 3)
    world = pts @ cam[:3, :3].T + cam[:3, 3]
    kind = frame.hits.kind
    ground = kind == rc.GROUND
    assert ground.mean() > 0.2
    np.testing.assert_allclose(world[ground, 1], 0.0, atol=1e-9 * np.abs(world[ground]).max())
    layout = scene.layout
    for j, wall in enumerate(layout.walls[:2]):  # the two facades: |d| = facade distance
        m = (kind == rc.WALL) & (frame.hits.index == j)
        assert m.sum() > 50
        _, d = layout.road.to_road(world[m, 0], world[m, 2])
        np.testing.assert_allclose(d, wall.value, atol=1e-7)
        assert np.all(world[m, 1] <= 1e-9)
    sky = ~np.isfinite(frame.depth.ravel())
    assert sky.any() and np.all(kind[sky] == rc.SKY)


@pytest.mark.parametrize("seed", [3, 4])
def test_static_scene_flow_equals_depth_and_pose_flow(seed: int) -> None:
    scene = _scene(seed, frames=3, parked_cars=4, oncoming_cars=0, lead_cars=0, crossing_cars=0)
    for i in (0, 1):
        frame = render(scene, i)
        gt = gt_flow(scene, i, frame)
        T = np.linalg.inv(scene.cam_to_world[i + 1]) @ scene.cam_to_world[i]
        ok = np.isfinite(frame.depth)
        X = _backproject(np.where(ok, frame.depth, 1.0), scene.K)
        Y = X @ T[:3, :3].T + T[:3, 3]
        h, w = frame.depth.shape
        v, u = np.mgrid[0:h, 0:w]
        fu = scene.K[0, 0] * Y[..., 0] / Y[..., 2] + scene.K[0, 2] - u
        fv = scene.K[1, 1] * Y[..., 1] / Y[..., 2] + scene.K[1, 2] - v
        m = ok & gt.in_view
        assert m.mean() > 0.5
        np.testing.assert_allclose(gt.flow[..., 0][m], fu[m], atol=1e-6)
        np.testing.assert_allclose(gt.flow[..., 1][m], fv[m], atol=1e-6)
        assert np.abs(gt.flow[m]).max() > 1.0  # the camera really moved
        assert not np.any(gt.visible & ~gt.in_view)


@pytest.mark.parametrize("seed", [5, 6])
def test_camera_poses_turn_and_change_speed(seed: int) -> None:
    scene = _scene(seed, frames=20, max_curvature=0.02)
    T = np.linalg.inv(scene.cam_to_world[1:]) @ scene.cam_to_world[:-1]
    steps = np.linalg.norm(T[:, :3, 3], axis=1)
    yaw = np.arctan2(T[:, 0, 2], T[:, 2, 2])
    assert (steps.max() - steps.min()) / steps.mean() > 0.1  # speed changes
    assert steps.min() > 0.2  # never stands still (10 fps, >= 2 m/s)
    assert np.abs(yaw).max() > 1e-3  # rotation between frames
    R = scene.cam_to_world[:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
