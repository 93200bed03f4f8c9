"""Warping on analytic scenes: two frames of a textured plane rendered independently in NumPy.

The texture is a smooth function of the plane's own 2D coordinates, so frame t+1 warped by the
true depth of frame t and the true pose reproduces frame t wherever the point is visible in both.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from jdof_pipe.geometry import sample_at, warp_by_depth_pose, warp_by_flow


H, W = 48, 160
K = np.array([[0.58 * W, 0, 0.5 * W], [0, 1.92 * H, 0.5 * H], [0, 0, 1]], dtype=np.float64)


def rays(h: int, w: int) -> np.ndarray:
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    return np.stack(((u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)), axis=-1)


def rot_y(a: float) -> np.ndarray:
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


# a plane tilted about x and y, n . X = d in camera-t coordinates
N0 = np.array([0.15, -0.25, 1.0]) / np.linalg.norm([0.15, -0.25, 1.0])
D0 = 8.0
E1 = np.cross([0.0, 1.0, 0.0], N0); E1 /= np.linalg.norm(E1)
E2 = np.cross(N0, E1)


def texture(X: np.ndarray) -> np.ndarray:
    """RGB in [0, 1] as a smooth function of plane coordinates (a, b) of points X ``(..., 3)``."""
    a, b = (X - D0 * N0) @ E1, (X - D0 * N0) @ E2
    return np.stack([0.5 + 0.2 * np.sin(1.3 * a + 0.4) * np.cos(0.9 * b),
                     0.5 + 0.2 * np.cos(0.7 * a - 1.1 * b),
                     0.5 + 0.15 * np.sin(0.8 * a + 1.2 * b + 1.0) + 0.1 * np.cos(2.1 * b)], axis=0)


def render(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Image ``(3, H, W)`` and depth ``(H, W)`` of the plane seen by a camera with X' = R X + t."""
    n1 = R @ N0
    d1 = D0 + n1 @ t
    r = rays(H, W)
    z = d1 / (r @ n1)
    Xc = r * z[..., None]                       # points in the camera's frame
    Xw = (Xc - t) @ R                           # back to camera-t frame: R^T (X' - t)
    return texture(Xw), z


def tensors(R: np.ndarray, t: np.ndarray):
    img_t, z_t = render(np.eye(3), np.zeros(3))
    img_t1, _ = render(R, t)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    f = lambda a: torch.from_numpy(np.ascontiguousarray(a)).float()
    return f(img_t[None]), f(img_t1[None]), f(z_t[None, None]), f(T[None]), f(K[None])


def test_warp_by_true_depth_and_pose_reproduces_frame_t() -> None:
    R, t = rot_y(math.radians(1.5)), np.array([0.3, 0.05, 0.6])
    img_t, img_t1, depth, T, Kt = tensors(R, t)
    warped, valid = warp_by_depth_pose(img_t1, depth, T, Kt)
    v = valid[0, 0]
    assert 0.6 < v.float().mean() < 0.995  # some pixels leave the view, most stay
    err = (warped - img_t).abs()[0][:, v]
    assert err.max() < 1e-2 and err.mean() < 2e-3
    # the wrong pose does not reproduce it: the check above can fail
    T_wrong = T.clone()
    T_wrong[0, 0, 3] += 0.3
    warped_wrong, valid_wrong = warp_by_depth_pose(img_t1, depth, T_wrong, Kt)
    assert (warped_wrong - img_t).abs()[0][:, valid_wrong[0, 0]].mean() > 10 * err.mean()


def test_validity_mask_is_the_set_that_stays_in_view() -> None:
    R, t = np.eye(3), np.array([0.5, 0.0, 0.0])
    img_t, img_t1, depth, T, Kt = tensors(R, t)
    _, valid = warp_by_depth_pose(img_t1, depth, T, Kt)
    r = rays(H, W)
    X = r * depth[0, 0].double().numpy()[..., None] + t
    u1, v1 = K[0, 0] * X[..., 0] / X[..., 2] + K[0, 2], K[1, 1] * X[..., 1] / X[..., 2] + K[1, 2]
    expect = (u1 >= 0) & (u1 <= W - 1) & (v1 >= 0) & (v1 <= H - 1)
    # away from the exact border (pure x motion keeps rows 0 and H-1 on it: float32 decides those)
    margin = np.minimum.reduce([np.abs(u1), np.abs(u1 - (W - 1)), np.abs(v1), np.abs(v1 - (H - 1))])
    clear = margin > 1e-3
    assert clear.mean() > 0.9
    assert np.array_equal(valid[0, 0].numpy()[clear], expect[clear])
    assert not expect.all() and (~expect[clear]).sum() >= 4 * H


def test_points_behind_the_camera_are_invalid() -> None:
    depth = torch.full((1, 1, 4, 6), 2.0)
    T = torch.eye(4)[None].clone()
    T[0, 2, 3] = -3.0  # moves every point to z = -1
    _, valid = warp_by_depth_pose(torch.rand(1, 3, 4, 6), depth, T, torch.from_numpy(K[None]).float())
    assert not valid.any()


def test_warp_by_analytic_flow_reproduces_frame_t() -> None:
    R, t = rot_y(math.radians(-1.0)), np.array([-0.2, 0.0, 0.8])
    img_t, img_t1, depth, _, _ = tensors(R, t)
    X = rays(H, W) * depth[0, 0].double().numpy()[..., None]
    Xp = X @ R.T + t
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    flow = np.stack((K[0, 0] * Xp[..., 0] / Xp[..., 2] + K[0, 2] - u,
                     K[1, 1] * Xp[..., 1] / Xp[..., 2] + K[1, 2] - v))
    warped, valid = warp_by_flow(img_t1, torch.from_numpy(flow[None]).float())
    err = (warped - img_t).abs()[0][:, valid[0, 0]]
    assert valid.float().mean() > 0.6 and err.max() < 1e-2


def test_sampling_convention_pixel_u_at_x_equals_u() -> None:
    img = torch.arange(12, dtype=torch.float32).reshape(1, 1, 3, 4)
    v, u = torch.meshgrid(torch.arange(3.0), torch.arange(4.0), indexing="ij")
    same, valid = sample_at(img, torch.stack((u, v))[None])
    assert torch.equal(same, img) and valid.all()
    half, valid = sample_at(img, torch.stack((u + 0.5, v))[None])
    assert torch.allclose(half[0, 0, :, :3], (img[0, 0, :, :3] + img[0, 0, :, 1:]) / 2)
    assert valid[0, 0, :, :3].all() and not valid[0, 0, :, 3].any()
