"""``segment_motion(mode="rigid")`` on an analytic scene: a road and a box ahead, whose rigid flow comes
from :func:`flow_from_depth_pose`; the flow agrees with it except where something moves."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from jdof_pipe.errors import UserError
from jdof_pipe.geometry import flow_from_depth_pose
from jdof_pipe.segmentation import segment_motion
from jdof_pipe.segmentation.rigid import disagrees

H, W = 128, 416
F = 0.58 * W
K = np.array([[F, 0.0, W / 2], [0.0, F, H / 2], [0.0, 0.0, 1.0]])
BOX = (-1.0, 1.0, -0.5, 1.65, 12.0)  # x0, x1, y0, y1 (m, camera t), depth: a box standing on the road ahead


def scene(forward: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Rigid flow ``(H, W, 2)`` of a camera 1.65 m above a road driving ``forward`` m forward (sky at
    100 m; -1: the flow t -> t-1 of the same drive), and the box's mask ``(H, W)``."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    dx, dy = (u - K[0, 2]) / F, (v - K[1, 2]) / F
    with np.errstate(divide="ignore"):
        z = np.where(dy > 0, np.minimum(1.65 / dy, 100.0), 100.0)
    x0, x1, y0, y1, zb = BOX
    box = (dx * zb >= x0) & (dx * zb <= x1) & (dy * zb >= y0) & (dy * zb <= y1) & (zb < z)
    z = np.where(box, zb, z)
    T = np.eye(4)
    T[2, 3] = -forward
    rigid = flow_from_depth_pose(torch.from_numpy(z)[None, None], torch.from_numpy(T)[None],
                                 torch.from_numpy(K)[None])
    return rigid[0].permute(1, 2, 0).numpy().astype(np.float32), box


def ring(mask: np.ndarray) -> np.ndarray:
    """The pixels within 1 px (8-neighbourhood) of the mask's outline, inside or out."""
    k = np.ones((3, 3), np.uint8)
    m = mask.astype(np.uint8)
    return cv2.dilate(m, k).astype(bool) & ~cv2.erode(m, k).astype(bool)


def test_the_flow_of_a_static_scene_is_its_rigid_flow() -> None:
    rigid, _ = scene()
    np.testing.assert_array_equal(segment_motion(rigid.copy(), mode="rigid", rigid=rigid), 0)


def test_a_box_with_3_px_of_own_motion_is_the_only_region() -> None:
    rigid, box = scene()
    assert np.linalg.norm(rigid[box], axis=1).max() < 5.0  # its rigid flow is small: 0.3 |rigid| < 1.5 px
    flow = rigid.copy()
    flow[box, 0] += 3.0  # own motion 3 px to the right
    labels = segment_motion(flow, mode="rigid", rigid=rigid)
    assert labels.max() == 1
    edge = ring(box)
    assert (labels[box & ~edge] == 1).all() and (labels[~box & ~edge] == 0).all()
    assert (labels == 1).sum() == box.sum() - 12  # the 5x5 majority vote takes 3 px off each corner


def test_the_relative_threshold_keeps_a_large_flow_with_20_percent_error_static() -> None:
    rigid, _ = scene()
    mag = np.linalg.norm(rigid, axis=2)
    near = mag > 8.0  # the near road: 20 % of its rigid flow is more than the 1.5 px absolute threshold
    assert near.sum() > 3000
    flow = np.where(near[..., None], 1.2 * rigid, rigid).astype(np.float32)
    assert (np.linalg.norm(flow - rigid, axis=2)[near] > 1.6).all()
    np.testing.assert_array_equal(segment_motion(flow, mode="rigid", rigid=rigid), 0)
    # the relative term is what keeps it: at 10 % the same error is motion
    strict = segment_motion(flow, mode="rigid", rigid=rigid, rigid_ratio=0.1)
    assert (strict[near] > 0).mean() > 0.95


def test_the_threshold_by_hand() -> None:
    rigid = np.array([[[0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [0.0, 1.0]]], np.float32)
    flow = np.array([[[1.4, 0.0], [12.9, 0.0], [13.1, 0.0], [0.0, 2.6]]], np.float32)
    # |d| = 1.4, 2.9, 3.1, 1.6 against max(1.5, 0.3 |rigid|) = 1.5, 3, 3, 1.5
    np.testing.assert_array_equal(disagrees(flow, rigid, 1.5, 0.3), [[False, False, True, True]])


def test_the_absolute_threshold_scales_with_the_image_width() -> None:
    rigid, box = scene()
    flow = rigid.copy()
    flow[box, 0] += 3.0
    # 4.4 px at 1216 is 1.5 px at 416; asked for 9 px (3.08 px at 416), 3 px of own motion are too little
    assert segment_motion(flow, mode="rigid", rigid=rigid, rigid_px=9.0).max() == 0
    assert segment_motion(flow, mode="rigid", rigid=rigid, rigid_px=8.5).max() == 1


def test_rigid_mode_needs_a_rigid_flow_of_the_same_shape() -> None:
    rigid, _ = scene()
    with pytest.raises(UserError, match="needs the rigid flow"):
        segment_motion(rigid, mode="rigid")
    with pytest.raises(UserError, match="shape"):
        segment_motion(rigid, mode="rigid", rigid=rigid[:, :-1])
    bad = rigid.copy()
    bad[3, 3, 0] = np.inf
    with pytest.raises(UserError, match="rigid flow has NaN or infinite"):
        segment_motion(rigid, mode="rigid", rigid=bad)


def leaves_view(rigid: np.ndarray) -> np.ndarray:
    """Where a pixel moved by ``rigid`` lands outside the image."""
    v, u = np.mgrid[0:H, 0:W]
    x, y = u + rigid[..., 0], v + rigid[..., 1]
    return (x < 0) | (x > W - 1) | (y < 0) | (y > H - 1)


def test_with_the_flows_to_t_minus_1_a_pixel_that_leaves_the_view_is_tested_backwards() -> None:
    rigid, box = scene()
    rigid_back, _ = scene(forward=-1.0)
    gone = leaves_view(rigid)
    bottom = gone & (np.mgrid[0:H, 0:W][0] > H - 12)
    assert bottom.sum() > 2000 and not (gone & box).any() and not leaves_view(rigid_back)[bottom].any()
    # the flow fails where the rigid flow leaves the image (nothing to match in t+1): 0 there; the box
    # moves 3 px right, seen from both frames; the flow to t-1 is right everywhere
    flow = np.where(gone[..., None], 0.0, rigid).astype(np.float32)
    flow[box, 0] += 3.0
    back = rigid_back.copy()
    back[box, 0] -= 3.0
    forward_only = segment_motion(flow, mode="rigid", rigid=rigid)
    assert (forward_only[bottom] > 0).mean() > 0.95  # the flow's failure reads as motion
    both = segment_motion(flow, mode="rigid", rigid=rigid, flow_back=back, rigid_back=rigid_back)
    assert both.max() == 1 and (both[bottom] == 0).all()
    edge = ring(box)
    assert (both[box & ~edge] == 1).all() and (both[~box & ~edge] == 0).all()
    # where the flow to t-1 disagrees too, the out-of-view pixel moves
    patch = bottom & (np.mgrid[0:H, 0:W][1] > W // 2 - 60) & (np.mgrid[0:H, 0:W][1] < W // 2 + 60)
    back[patch, 0] += 4.0
    moved = segment_motion(flow, mode="rigid", rigid=rigid, flow_back=back, rigid_back=rigid_back)
    assert moved.max() == 2 and (moved[patch & ~ring(patch)] > 0).all() and (moved[bottom & ~patch] == 0).mean() > 0.95
    with pytest.raises(UserError, match="go together"):
        segment_motion(flow, mode="rigid", rigid=rigid, flow_back=back)


def test_a_pixel_whose_flow_leaves_the_view_is_tested_backwards_too() -> None:
    """Where the flow itself leaves the image and the rigid flow does not (a depth predicted too far
    keeps the near road in view), the pixel is tested against t-1 as well; the rigid flow here is
    60 % of the true one near the bottom, the rigid flow to t-1 exact."""
    true, box = scene()
    rigid_back, _ = scene(forward=-1.0)
    rows = np.mgrid[0:H, 0:W][0]
    near = rows > H - 24                                             # the near road
    rigid = np.where(near[..., None], np.float32(0.6) * true, true).astype(np.float32)
    exits = leaves_view(true) & ~leaves_view(rigid)
    assert exits.sum() > 1000 and not (exits & box).any()
    forward_only = segment_motion(true, mode="rigid", rigid=rigid)
    assert (forward_only[exits] > 0).mean() > 0.9                     # 0.4 of the flow off: "moving"
    labels = segment_motion(true, mode="rigid", rigid=rigid, flow_back=rigid_back, rigid_back=rigid_back)
    assert (labels[exits & ~ring(exits)] == 0).all()                  # t-1 agrees: static
    inside = near & ~leaves_view(true)                               # in view both ways: forward only
    assert (labels[inside & ~ring(inside)] > 0).mean() > 0.9


def test_in_view_by_hand_on_a_block_grid() -> None:
    from jdof_pipe.flow.validity import in_view

    # 2x2 blocks of a 4x6 image: block centres at x 0.5, 2.5, 4.5 and y 0.5, 2.5; the last column is x 5
    grid = np.zeros((2, 3, 2), np.float32)
    grid[0, 0] = (-0.5, 0.0)   # lands on x 0: in
    grid[0, 1] = (-2.6, 0.0)   # x -0.1: out
    grid[0, 2] = (0.5, 0.0)    # x 5.0: in
    grid[1, 0] = (0.0, 0.6)    # y 3.1: out
    grid[1, 2] = (0.6, 0.0)    # x 5.1: out
    np.testing.assert_array_equal(in_view(grid, 2, (4, 6)), [[True, False, True], [False, True, False]])
