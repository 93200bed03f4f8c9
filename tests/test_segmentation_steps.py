"""The steps of the motion segmentation, each against a hand-computed or independent result."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from jdof_pipe.segmentation import region_stats
from jdof_pipe.segmentation.edges import core_mask, flow_gradient
from jdof_pipe.segmentation.fill import UNLABELLED, fill_unlabelled
from jdof_pipe.segmentation.regions import areas, block_core, components, drop_small, sort_by_area
from jdof_pipe.segmentation.smooth import composite_box_kernel, smooth_flow


def test_composite_kernel_by_hand() -> None:
    k = composite_box_kernel((3, 5, 9))
    assert k.shape == (15,)
    # box3 * box5 = [1 2 3 3 3 2 1] / 15; * box9 (1/9 over 9 taps): at offsets 0 and +-1 the
    # window covers all seven taps (1/9), at +-2 it loses the outer 1 (14/135), at +-7 only it
    np.testing.assert_allclose(k[6:9], 1 / 9, rtol=1e-6)
    assert k[5] == pytest.approx(14 / 135) and k[9] == pytest.approx(14 / 135)
    assert k[0] == pytest.approx(1 / 135) and k.sum() == pytest.approx(1.0)
    np.testing.assert_array_equal(composite_box_kernel(()), [1.0])
    with pytest.raises(ValueError):
        composite_box_kernel((4,))


@pytest.mark.parametrize("shape", [(40, 57), (9, 31)])
def test_smoothing_equals_three_chained_mean_filters(shape: tuple[int, int]) -> None:
    flow = np.random.default_rng(0).normal(0, 5, (*shape, 2)).astype(np.float32)
    chained = cv2.blur(cv2.blur(cv2.blur(flow, (3, 3)), (5, 5)), (9, 9))
    np.testing.assert_allclose(smooth_flow(flow), chained, atol=1e-5)  # borders included


def test_gradient_is_in_px_per_px() -> None:
    # u = 0.3 x, v = -0.7 y: the derivatives are 0.3 and 0.7 everywhere (linear fields survive
    # the mean filters unchanged away from the border)
    ys, xs = np.mgrid[0:48, 0:64].astype(np.float32)
    flow = np.dstack([0.3 * xs, -0.7 * ys])
    g = flow_gradient(smooth_flow(flow))
    np.testing.assert_allclose(g[10:-10, 10:-10], 0.7, rtol=1e-4)
    core = core_mask(smooth_flow(flow), 0.69)[10:-10, 10:-10]
    assert (core == 0).all()
    assert (core_mask(smooth_flow(flow), 0.71)[10:-10, 10:-10] == 255).all()


@pytest.mark.parametrize("step,split", [(4.4, False), (4.6, True)])
def test_step_edge_threshold_by_hand(step: float, split: bool) -> None:
    # a vertical step of height d: after the mean filters the steepest central difference is
    # d * (k[0] + k[1]) / 2 = d / 9 px/px (flat kernel top), so 0.5 is reached at d = 4.5
    flow = np.zeros((64, 160, 2), np.float32)
    flow[:, 64:, 0] = step
    g = flow_gradient(smooth_flow(flow))
    assert g.max() == pytest.approx(step / 9, rel=1e-4)
    from jdof_pipe.segmentation import segment_motion

    labels = segment_motion(flow, min_area=0, scale=1)  # the paper's kernels, unscaled at 160 px
    assert labels.max() == (1 if split else 0)
    if split:  # the larger side (right) is label 0; the boundary sits on the step
        assert (labels[:, :62] == 1).all() and (labels[:, 66:] == 0).all()


def test_block_core_keeps_thin_outlines() -> None:
    core = np.full((6, 7), 255, np.uint8)
    core[:, 3] = 0  # a one-pixel edge column
    grid = block_core(core, 2)
    assert grid.shape == (3, 4)
    np.testing.assert_array_equal(grid[:, 1], 0)  # the block holding column 3 is an edge block
    assert (grid[:, [0, 2, 3]] == 255).all()


def test_fill_goes_to_the_nearest_region() -> None:
    lab = np.full((5, 12), UNLABELLED, np.uint8)
    lab[:, 0] = 0
    lab[:, 11] = 1
    out = fill_unlabelled(lab.copy())
    # both fronts advance a column per round and meet between columns 5 and 6
    assert (out[:, :6] == 0).all() and (out[:, 6:] == 1).all()
    np.testing.assert_array_equal(fill_unlabelled(np.full((3, 3), UNLABELLED, np.uint8)), 0)


def test_components_are_8_connected_and_capped() -> None:
    grid = np.zeros((6, 6), np.uint8)
    grid[0, 0] = grid[1, 1] = 255          # diagonal neighbours: one component
    grid[4, 4] = grid[4, 5] = grid[5, 4] = 255
    lab = components(grid)
    assert lab[0, 0] == lab[1, 1] != UNLABELLED
    assert len({lab[4, 4], lab[0, 0]}) == 2 and (lab[grid == 0] == UNLABELLED).all()
    dots = np.zeros((40, 40), np.uint8)
    dots[::2, ::2] = 255                   # 400 isolated pixels
    dots[0:3, 0:3] = 255                   # one bigger blob
    capped = components(dots, max_regions=10)
    assert set(np.unique(capped)) == set(range(10)) | {UNLABELLED}
    assert capped[1, 1] != UNLABELLED      # the largest survives the cap


def test_drop_small_merges_into_longest_border() -> None:
    lab = np.zeros((20, 30), np.uint8)
    lab[:, 15:] = 1
    lab[8:12, 12:17] = 2   # 20 px: borders 0 on 4 + 3 + 3 = 10 pairs, 1 on 4 + 2 + 2 = 8
    lab[2:4, 14:18] = 3    # 8 px: borders 0 on 2 + 1 + 1 = 4 pairs, 1 on 2 + 3 + 3 = 8
    out, area = drop_small(lab, areas(lab), min_area=21)
    assert set(np.unique(out)) == {0, 1}
    assert (out[8:12, 12:17] == 0).all() and (out[2:4, 14:18] == 1).all()  # whole regions merge
    np.testing.assert_array_equal(area[:2], [(out == 0).sum(), (out == 1).sum()])
    same, same_area = drop_small(lab, areas(lab), min_area=0)
    assert same is lab and (same_area == areas(lab)).all()


def test_sort_by_area_orders_and_groups() -> None:
    lab = np.array([[5, 5, 5, 7], [9, 9, 7, 7], [9, 9, 9, 9]], np.uint8)
    np.testing.assert_array_equal(sort_by_area(lab, areas(lab)), [[1, 1, 1, 2], [0, 0, 2, 2], [0, 0, 0, 0]])
    primary = np.zeros(256, bool)
    primary[[5, 9]] = True
    np.testing.assert_array_equal(sort_by_area(lab, areas(lab), primary),
                                  [[0, 0, 0, 1], [0, 0, 1, 1], [0, 0, 0, 0]])
    absent = np.zeros(256, bool)
    absent[3] = True  # no pixel carries a primary label: numbering still starts at 0
    np.testing.assert_array_equal(np.unique(sort_by_area(lab, areas(lab), absent)), [0, 1, 2])


def test_region_stats_by_hand() -> None:
    labels = np.zeros((4, 6), np.uint8)
    labels[1:3, 2:5] = 1
    labels[3, 5] = 2
    flow = np.zeros((4, 6, 2), np.float32)
    flow[..., 0] = np.arange(6)[None, :]
    flow[..., 1] = 2.0
    rows = region_stats(labels, flow)
    assert [r["region"] for r in rows] == [0, 1, 2]
    r1 = rows[1]
    assert (r1["area"], r1["x0"], r1["y0"], r1["x1"], r1["y1"]) == (6, 2, 1, 5, 3)
    assert r1["mean_u"] == pytest.approx(3.0) and r1["mean_v"] == pytest.approx(2.0)
    assert r1["fraction"] == pytest.approx(6 / 24)
    r0 = rows[0]
    assert (r0["area"], r0["x0"], r0["y0"], r0["x1"], r0["y1"]) == (17, 0, 0, 6, 4)
    assert r0["mean_u"] == pytest.approx((flow[..., 0][labels == 0]).mean())
    assert rows[2]["x0"] == 5 and rows[2]["x1"] == 6 and rows[2]["area"] == 1
    with pytest.raises(ValueError):
        region_stats(labels, flow[:3])
