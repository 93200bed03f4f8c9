"""``segment_motion(mode="residual")``: ego-motion fit, the static-motion residual, segmentation."""

from __future__ import annotations

import numpy as np
import pytest

from jdof_pipe.segmentation import segment_motion
from jdof_pipe.segmentation.egomotion import EgoMotion, fit_egomotion
from jdof_pipe.segmentation.residual import residual_field
from tests.scenes import assert_valid_labels, best_iou
from tests.scenes import CROSSING, OVERTAKING, POLE, Box, Scene, make_scene, rot_y


@pytest.fixture(scope="module")
def street() -> Scene:
    return make_scene(boxes=(OVERTAKING, CROSSING, POLE), yaw=0.005)


def test_egomotion_fit_recovers_the_camera_motion(street: Scene) -> None:
    ego = fit_egomotion(street.flow, street.K)
    np.testing.assert_allclose(ego.R, rot_y(0.005), atol=2e-4)
    np.testing.assert_allclose(ego.t, [0.0, 0.0, -1.0], atol=2e-3)  # unit length, forward
    again = fit_egomotion(street.flow, street.K)
    assert (again.R == ego.R).all() and (again.t == ego.t).all()  # deterministic RANSAC


def test_still_turning_camera_is_a_rotation() -> None:
    s = make_scene(forward=0.0, yaw=0.01)
    ego = fit_egomotion(s.flow, s.K)
    np.testing.assert_array_equal(ego.t, 0.0)
    np.testing.assert_allclose(ego.R, rot_y(0.01), atol=1e-4)
    # with noise the essential matrix fits a little better by chance; the margin keeps the rotation
    noisy = s.flow + np.random.default_rng(0).normal(0, 0.3, s.flow.shape).astype(np.float32)
    np.testing.assert_array_equal(fit_egomotion(noisy, s.K).t, 0.0)


def test_residual_by_hand() -> None:
    # camera moving forward, no rotation, focus of expansion at the principal point (50, 40):
    # static points move straight away from it
    K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    ego = EgoMotion(R=np.eye(3), t=np.array([0.0, 0.0, -1.0]), K=K, inlier_fraction=1.0)
    flow = np.zeros((1, 4, 2), np.float32)
    # pixels (0..3, 0): all left of and above the FoE, direction away = (-50, -40) etc.
    d = np.array([[-50.0, -40.0], [-49.0, -40.0], [-48.0, -40.0], [-47.0, -40.0]])
    away = d / np.linalg.norm(d, axis=1, keepdims=True)
    flow[0, 0] = 3 * away[0]                         # static: radial, outwards
    flow[0, 1] = -2 * away[1]                        # towards the FoE: impossible for static
    flow[0, 2] = 2 * away[2] + 1.5 * away[2][::-1] * (1, -1)  # outward plus 1.5 px sideways
    res, parallax = residual_field(flow, ego)
    np.testing.assert_allclose(res[0, :3], [0.0, 2.0, 1.5], atol=1e-4)
    np.testing.assert_allclose(parallax[0, :3], [3.0, 2.0, np.hypot(2.0, 1.5)], atol=1e-4)
    assert res[0, 3] == 0.0  # no flow at all is static (a point at infinity)


def test_moving_cars_found_and_static_pole_ignored(street: Scene) -> None:
    labels = segment_motion(street.flow, mode="residual", K=street.K)
    assert_valid_labels(labels, street.flow.shape[:2])
    assert labels.max() == 2
    for mask in street.masks[:2]:
        label, score = best_iou(labels, mask)
        assert label > 0 and score >= 0.8
    assert (labels[street.masks[2]] == 0).mean() > 0.95  # depth edge, no motion: static


@pytest.mark.parametrize("focal", [0.5, 0.75])
def test_guessed_intrinsics_still_work(focal: float) -> None:
    s = make_scene(boxes=(OVERTAKING, CROSSING), yaw=0.005, f=focal * 1216)
    labels = segment_motion(s.flow, mode="residual")  # guesses f = 0.58 w
    for mask in s.masks:
        assert best_iou(labels, mask)[1] >= 0.8


def test_static_scenes_are_one_region() -> None:
    for s in (make_scene(yaw=-0.02), make_scene(forward=0.0, yaw=0.0), make_scene(forward=0.0, yaw=0.01)):
        np.testing.assert_array_equal(segment_motion(s.flow, mode="residual", K=s.K), 0)


def test_crossing_car_seen_from_a_still_camera() -> None:
    s = make_scene(boxes=(CROSSING,), forward=0.0, yaw=0.01)
    labels = segment_motion(s.flow, mode="residual", K=s.K)
    label, score = best_iou(labels, s.masks[0])
    assert labels.max() == 1 and label == 1 and score >= 0.95


def test_motion_along_the_epipolar_lines_is_invisible() -> None:
    # a car ahead, slower than us in our direction: its flow is what a static point farther away
    # would do; the documented limit of any two-frame method without depth
    slower = Box(-1.0, 1.0, 0.15, 1.65, 20.0, move=(0.0, 0.0, 0.5))
    s = make_scene(boxes=(slower,))
    assert (segment_motion(s.flow, mode="residual", K=s.K)[s.masks[0]] == 0).all()


def test_residual_tolerates_moderate_noise(street: Scene) -> None:
    noisy = street.flow + np.random.default_rng(1).normal(0, 0.5, street.flow.shape).astype(np.float32)
    labels = segment_motion(noisy, mode="residual", K=street.K)
    assert labels.max() == 2
    for mask in street.masks[:2]:
        assert best_iou(labels, mask)[1] >= 0.8


def test_min_area_applies(street: Scene) -> None:
    # the crossing car (~8300 px) goes with min_area 9000, the overtaking one (~23000 px) stays
    labels = segment_motion(street.flow, mode="residual", K=street.K, min_area=9000)
    assert labels.max() == 1 and best_iou(labels, street.masks[0])[1] >= 0.8
    assert (labels[street.masks[1]] == 0).all()  # merged into the static region around it


@pytest.mark.parametrize("shape", [(4, 4), (5, 41), (17, 9)])
def test_tiny_and_incoherent_flows_keep_the_invariants(shape: tuple[int, int]) -> None:
    flow = np.random.default_rng(0).normal(0, 3, (*shape, 2)).astype(np.float32)
    for block in (1, 2):  # scale=1: use the block as given (the default scales it to 1 this small)
        assert_valid_labels(segment_motion(flow, mode="residual", min_area=0, block=block, scale=1), shape)
