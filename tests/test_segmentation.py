"""``segment_motion(mode="paper")`` on analytic flow fields: cars recovered, label invariants, areas."""

from __future__ import annotations

import numpy as np
import pytest

from jdof_pipe.errors import UserError
from jdof_pipe.segmentation import effective_min_area, segment_motion
from jdof_pipe.segmentation.edges import core_mask
from jdof_pipe.segmentation.smooth import smooth_flow
from tests.scenes import CROSSING, OVERTAKING, POLE, Box, Scene, assert_valid_labels, best_iou, iou, make_scene


@pytest.fixture(scope="module")
def street() -> Scene:
    """352 x 1216, forward 1 m and a slight turn, an overtaking car, a crossing car, a static pole."""
    return make_scene(boxes=(OVERTAKING, CROSSING, POLE), yaw=0.005)


def test_cars_recovered_on_exact_flow(street: Scene) -> None:
    labels = segment_motion(street.flow)
    assert_valid_labels(labels, street.flow.shape[:2])
    found = [best_iou(labels, m) for m in street.masks]
    for (label, score), name in zip(found, ("overtaking", "crossing", "pole")):
        assert label > 0 and score >= 0.8, (name, label, score)
    assert len({label for label, _ in found}) == 3
    # the pole is static but a depth edge: the paper's method outlines it too (residual mode does not)
    assert labels.max() == 3  # and nothing else: road, facades and far plane are one region
    background = ~np.logical_or.reduce(street.masks)
    assert (labels[background] == 0).mean() > 0.98


def test_static_scene_is_one_region() -> None:
    s = make_scene(yaw=0.005)
    assert core_mask(smooth_flow(s.flow), 0.5).min() == 0  # the near road corners do exceed 0.5 ...
    np.testing.assert_array_equal(segment_motion(s.flow), 0)  # ... but enclose nothing


@pytest.mark.parametrize("value", [(0.0, 0.0), (5.0, -3.0), (-40.0, 12.5)])
def test_uniform_flow_is_one_region(value: tuple[float, float]) -> None:
    flow = np.empty((96, 200, 2), np.float32)
    flow[...] = value
    labels = segment_motion(flow, min_area=0)
    assert labels.dtype == np.uint8
    np.testing.assert_array_equal(labels, 0)


def test_effective_min_area_scales_with_image_area() -> None:
    assert effective_min_area((352, 1216)) == 3000
    assert effective_min_area((176, 608)) == pytest.approx(750)
    assert effective_min_area((352, 1216, 2), 5000) == 5000
    assert effective_min_area((704, 1216), 1000) == pytest.approx(2000)


@pytest.mark.parametrize("scale", [1, 2])
def test_min_area_drops_small_regions_at_every_size(scale: int) -> None:
    # a box of ~1000 px at 176 x 608 (~4000 px at 352 x 1216) moving sideways: kept with
    # min_area 2000 (scaled: 500 / 2000 px), gone with 8000 (2000 / 8000 px) at both sizes
    h, w = 176 * scale, 608 * scale
    flow = np.zeros((h, w, 2), np.float32)
    y0, x0, bh, bw = 60 * scale, 300 * scale, 25 * scale, 40 * scale
    flow[y0:y0 + bh, x0:x0 + bw, 0] = 12.0
    box = np.zeros((h, w), bool)
    box[y0:y0 + bh, x0:x0 + bw] = True
    kept = segment_motion(flow, min_area=2000)
    assert_valid_labels(kept, (h, w))
    assert kept.max() == 1 and iou(kept == 1, box) >= 0.8
    area = (kept == 1).sum()
    assert effective_min_area((h, w), 2000) < area < effective_min_area((h, w), 8000)
    np.testing.assert_array_equal(segment_motion(flow, min_area=8000), 0)  # merged into the road


def test_small_island_inside_a_car_joins_the_car(street: Scene) -> None:
    flow = street.flow.copy()
    car = street.masks[0]
    ys, xs = np.nonzero(car)
    cy, cx = int(ys.mean()), int(xs.mean())
    flow[cy - 10:cy + 10, cx - 10:cx + 10] += (15.0, 0.0)  # a 400 px patch of wrong flow
    labels = segment_motion(flow)
    label, score = best_iou(labels, car)
    assert label > 0 and score >= 0.8
    assert (labels[cy - 10:cy + 10, cx - 10:cx + 10] == label).all()
    assert labels.max() == 3


def test_mean_filters_make_it_robust_to_noise(street: Scene) -> None:
    noisy = street.flow + np.random.default_rng(0).normal(0, 1.0, street.flow.shape).astype(np.float32)
    labels = segment_motion(noisy)
    assert_valid_labels(labels, noisy.shape[:2])
    assert labels.max() == 3
    for mask in street.masks:
        assert best_iou(labels, mask)[1] >= 0.8
    # without the mean filters the same noise turns most pixels into edges and the cars are lost
    assert (core_mask(smooth_flow(noisy, ()), 0.5) == 0).mean() > 0.5
    raw = segment_motion(noisy, kernels=())
    assert max(best_iou(raw, m)[1] for m in street.masks[:2]) < 0.5


def _ring(gap: int, h: int = 352, w: int = 1216) -> tuple[np.ndarray, np.ndarray]:
    """A 3 px outline (flow 30 px) around a box whose inside moves like the outside, with a
    ``gap`` px opening in its top side, at the paper's size (sizes unscaled); returns (flow, box
    mask)."""
    flow = np.zeros((h, w, 2), np.float32)
    y0, y1, x0, x1 = 50, 130, 200, 360
    flow[y0:y1, x0:x1, 0] = 30.0
    flow[y0 + 3:y1 - 3, x0 + 3:x1 - 3, 0] = 0.0
    c = (x0 + x1) // 2
    flow[y0:y0 + 3, c - gap // 2:c - gap // 2 + gap, 0] = 0.0
    box = np.zeros((h, w), bool)
    box[y0:y1, x0:x1] = True
    return flow, box


def test_approximately_enclosed_outline_is_filled() -> None:
    flow, box = _ring(gap=16)
    closed = segment_motion(flow, min_area=3000)
    assert closed.max() == 1 and iou(closed == 1, box) >= 0.8
    # without bridging the inside leaks out through the gap (only slivers of the outline remain)
    assert best_iou(segment_motion(flow, min_area=3000, bridge=0), box)[1] < 0.5
    wide, _ = _ring(gap=40)
    assert best_iou(segment_motion(wide, min_area=3000), box)[1] < 0.5  # not enclosed at all


def test_region_touching_the_border_is_kept() -> None:
    # an overtaking car half out of the picture on the right: its outline is closed by the border
    car = Box(3.5, 6.0, 0.15, 1.65, 6.0, move=(0.0, 0.0, 1.5))
    s = make_scene(boxes=(car,))
    assert s.masks[0][:, -1].any()
    labels = segment_motion(s.flow)
    label, score = best_iou(labels, s.masks[0])
    assert label > 0 and score >= 0.8


def test_exact_labelling_grid_agrees(street: Scene) -> None:
    fast = segment_motion(street.flow)
    exact = segment_motion(street.flow, block=1)
    assert_valid_labels(exact, fast.shape)
    assert exact.max() == fast.max()
    assert (exact == fast).mean() > 0.99


def test_at_most_255_regions() -> None:
    flow = np.zeros((160, 480, 2), np.float32)
    for i in range(20):
        for j in range(30):
            flow[8 * i + 2:8 * i + 6, 16 * j + 2:16 * j + 12, 0] = 20.0 + 3 * (i + j)
    labels = segment_motion(flow, min_area=0, kernels=(), bridge=0, block=1)
    assert labels.dtype == np.uint8
    assert_valid_labels(labels, flow.shape[:2])
    assert labels.max() == 254


def test_odd_sizes_keep_the_invariants(street: Scene) -> None:
    flow = np.ascontiguousarray(street.flow[:351, :1215])
    labels = segment_motion(flow)
    assert_valid_labels(labels, (351, 1215))
    assert best_iou(labels, street.masks[1][:351, :1215])[1] >= 0.8


@pytest.mark.parametrize("shape", [(4, 4), (5, 41), (17, 9)])
def test_tiny_flows_keep_the_invariants(shape: tuple[int, int]) -> None:
    flow = np.random.default_rng(0).normal(0, 3, (*shape, 2)).astype(np.float32)
    for block in (1, 2):  # scale=1: use the block as given (the default scales it to 1 this small)
        assert_valid_labels(segment_motion(flow, min_area=0, block=block, scale=1), shape)


def test_bad_input_is_a_user_error() -> None:
    flow = np.zeros((32, 32, 2), np.float32)
    with pytest.raises(UserError, match=r"\(H, W, 2\)"):
        segment_motion(np.zeros((32, 32, 3), np.float32))
    with pytest.raises(UserError, match=r"H, W >= 4"):
        segment_motion(np.zeros((3, 32, 2), np.float32))
    with pytest.raises(UserError, match="mode"):
        segment_motion(flow, mode="magic")
    with pytest.raises(UserError, match="threshold"):
        segment_motion(flow, threshold=0.0)
    with pytest.raises(UserError, match="min_area"):
        segment_motion(flow, min_area=-1)
    bad = flow.copy()
    bad[3, 4, 1] = np.nan
    with pytest.raises(UserError, match="NaN"):
        segment_motion(bad)
