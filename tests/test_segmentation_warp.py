"""Frame t+1's labels by forward warping (``jdof_pipe.segmentation.warp_labels``) on analytic scenes."""

from __future__ import annotations

import numpy as np
import pytest

from jdof_pipe.segmentation.warp_labels import splat_labels, warp_labels

H, W = 40, 60
TOP, LEFT, SIDE = 10, 15, 12  # the square region 1 in frame t: rows 10..21, columns 15..26


def square_scene(du: float, dv: float) -> tuple[np.ndarray, np.ndarray]:
    """Label 1 on the square over a static background (flow 0); the square's flow is (du, dv)."""
    labels = np.zeros((H, W), np.uint8)
    labels[TOP:TOP + SIDE, LEFT:LEFT + SIDE] = 1
    flow = np.zeros((H, W, 2), np.float32)
    flow[labels == 1] = (du, dv)
    return labels, flow


@pytest.mark.parametrize("du, dv", [(3.0, -2.0), (-7.0, 5.0), (0.0, 0.0)])
def test_integer_translation_moves_the_square_exactly(du: float, dv: float) -> None:
    labels, flow = square_scene(du, dv)
    expected = np.zeros_like(labels)
    expected[TOP + int(dv):TOP + int(dv) + SIDE, LEFT + int(du):LEFT + int(du) + SIDE] = 1
    np.testing.assert_array_equal(warp_labels(labels, flow), expected)


@pytest.mark.parametrize("du, dv", [(2.5, 1.3), (-3.7, 0.5), (4.49, -2.51)])
def test_subpixel_translation_is_the_square_within_one_pixel(du: float, dv: float) -> None:
    labels, flow = square_scene(du, dv)
    out = warp_labels(labels, flow)
    # the true square in t+1 covers [LEFT + du - 0.5, LEFT + du + SIDE - 0.5) (pixel centres at integers)
    v, u = np.mgrid[0:H, 0:W]
    du_in = np.minimum(u - (LEFT + du - 0.5), (LEFT + du + SIDE - 0.5) - u)
    dv_in = np.minimum(v - (TOP + dv - 0.5), (TOP + dv + SIDE - 0.5) - v)
    depth = np.minimum(du_in, dv_in)  # > 0 inside the true square, < 0 outside
    assert (out[depth > 1] == 1).all() and (out[depth < -1] == 0).all()
    assert out.sum() == SIDE * SIDE  # a uniform shift tears no hole and piles nothing up


def test_the_moving_region_occludes_the_background() -> None:
    # the square moves right onto background pixels that stay where they are: label 1 wins there,
    # and the strip it uncovers (nobody lands on it) is label 0
    labels, flow = square_scene(5.0, 0.0)
    out = warp_labels(labels, flow)
    assert (out[TOP:TOP + SIDE, LEFT + SIDE:LEFT + SIDE + 5] == 1).all()
    assert (out[TOP:TOP + SIDE, LEFT:LEFT + 5] == 0).all()


def test_of_two_dynamic_regions_the_faster_one_is_in_front() -> None:
    labels = np.zeros((H, W), np.uint8)
    labels[10:20, 10:20] = 1  # larger region, still
    labels[10:20, 30:36] = 2  # moves 15 px left, over region 1's right half
    flow = np.zeros((H, W, 2), np.float32)
    flow[labels == 2] = (-15.0, 0.0)
    out = warp_labels(labels, flow)
    assert (out[10:20, 15:20] == 2).all() and (out[10:20, 10:15] == 1).all()
    assert (out[10:20, 30:36] == 0).all()  # uncovered


def test_a_stretching_region_has_its_splatting_holes_closed() -> None:
    # a region coming nearer expands by 1.5x about its left edge: forward splatting alone leaves
    # every third column empty (or landed on by the static background behind it)
    labels = np.zeros((H, W), np.uint8)
    labels[10:20, 10:22] = 1
    flow = np.zeros((H, W, 2), np.float32)
    u = np.arange(W, dtype=np.float32)
    flow[labels == 1, 0] = np.broadcast_to(0.5 * (u - 10), (H, W))[labels == 1]
    splat = splat_labels(labels, flow)
    assert (splat[10:20, 10:28] == 0).any()  # holes
    out = warp_labels(labels, flow)
    expected = np.zeros_like(labels)
    expected[10:20, 10:28] = 1  # u -> 10 + 1.5 (u - 10) for u = 10..21: 10 .. 26.5, rounded up to 27
    np.testing.assert_array_equal(out, expected)


def test_pixels_leaving_the_picture_are_dropped() -> None:
    labels, flow = square_scene(-20.0, 0.0)  # columns 15..26 -> -5..6
    out = warp_labels(labels, flow)
    expected = np.zeros_like(labels)
    expected[TOP:TOP + SIDE, 0:7] = 1
    np.testing.assert_array_equal(out, expected)
