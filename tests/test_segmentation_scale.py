"""Resolution scaling of the paper's pixel sizes, and the hybrid mode, on analytic scenes."""

from __future__ import annotations

import numpy as np
import pytest

from jdof_pipe.segmentation import segment_motion
from jdof_pipe.segmentation.scale import scale_block, scale_kernels, width_scale
from tests.scenes import assert_valid_labels, best_iou
from tests.scenes import Box, make_scene

# crosses outwards at 0.15 m per frame, 15 m ahead: a flow step of ~5 px at 1216, ~1.7 px at 416
SLOW_CROSSING = Box(-4.0, -1.5, 0.15, 1.65, 15.0, move=(-0.15, 0.0, 0.0))
ONCOMING = Box(-4.0, -2.0, 0.15, 1.65, 14.0, move=(0.0, 0.0, -1.0))    # left lane, towards us
PULLING_AWAY = Box(0.5, 2.5, 0.15, 1.65, 12.0, move=(0.0, 0.0, 1.6))  # ahead, faster than us


@pytest.mark.parametrize("width,kernels,block", [(1216, (3, 5, 9), 2), (608, (1, 3, 5), 1),
                                                 (416, (1, 1, 3), 1), (2432, (7, 11, 19), 4)])
def test_sizes_scale_with_the_width(width: int, kernels: tuple[int, ...], block: int) -> None:
    s = width_scale(width)
    assert scale_kernels((3, 5, 9), s) == kernels
    assert scale_block(2, s) == block
    assert scale_kernels((3, 5, 9), 0.01) == (1, 1, 1)


@pytest.mark.parametrize("h,w", [(352, 1216), (128, 416)])
def test_small_step_found_at_every_size(h: int, w: int) -> None:
    s = make_scene(h=h, w=w, boxes=(SLOW_CROSSING,), yaw=0.005)
    labels = segment_motion(s.flow)
    assert_valid_labels(labels, (h, w))
    label, score = best_iou(labels, s.masks[0])
    assert label > 0 and score >= 0.9


def test_unscaled_kernels_lose_the_small_step_at_low_resolution() -> None:
    # the paper's 15-tap smoothing applied to a 416 px image flattens a 1.7 px step below 0.5 px/px
    s = make_scene(h=128, w=416, boxes=(SLOW_CROSSING,), yaw=0.005)
    np.testing.assert_array_equal(segment_motion(s.flow, scale=1), 0)


@pytest.mark.parametrize("h,w", [(352, 1216), (128, 416)])
def test_hybrid_is_the_union_of_what_each_mode_sees(h: int, w: int) -> None:
    s = make_scene(h=h, w=w, boxes=(ONCOMING, PULLING_AWAY))
    seen = {m: [best_iou(segment_motion(s.flow, mode=m, K=s.K), mask) for mask in s.masks]
            for m in ("paper", "residual", "hybrid")}
    # oncoming: along the epipolar lines, only a flow discontinuity; pulling away: no outline on
    # three sides against the far background, but towards the focus of expansion
    assert seen["paper"][0][1] >= 0.9 and seen["paper"][1][1] < 0.2
    assert seen["residual"][0][1] < 0.2 and seen["residual"][1][1] >= 0.85
    hybrid = segment_motion(s.flow, mode="hybrid", K=s.K)
    assert_valid_labels(hybrid, (h, w))
    assert hybrid.max() == 2 and all(lab > 0 and iou >= 0.85 for lab, iou in seen["hybrid"])
    assert seen["hybrid"][0][0] != seen["hybrid"][1][0]
