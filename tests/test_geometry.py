"""Geometry on analytic scenes: rigid flow from depth + pose, Rodrigues, pose inverse, intrinsics.

Every expected value here is computed in float64 NumPy from the pinhole model written out in the
test (ray = ((u - cx)/fx, (v - cy)/fy, 1), plane intersection, X' = R X + t, u' = fx X'/Z' + cx),
independently of jdof_pipe.geometry.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import torch

from jdof_pipe.geometry import (axis_angle_to_matrix, backproject, flow_from_depth_pose, invert_pose,
                                pose_vec_to_mat, project, resize_flow, scale_intrinsics)


def kitti_like_K(h: int, w: int) -> np.ndarray:
    """monodepth2's normalised KITTI intrinsics scaled to (h, w)."""
    return np.array([[0.58 * w, 0, 0.5 * w], [0, 1.92 * h, 0.5 * h], [0, 0, 1]], dtype=np.float64)


def rays(h: int, w: int, K: np.ndarray) -> np.ndarray:
    """Unit-z rays ``(H, W, 3)`` through pixel centres u = column, v = row."""
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    return np.stack(((u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)), axis=-1)


def rot_y(a: float) -> np.ndarray:
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def box_depth(r: np.ndarray) -> np.ndarray:
    """Depth of a street-like box: ground y = 1.5, left wall x = -4, right wall x = 5, end wall z = 25."""
    planes = [(np.array([0.0, 1.0, 0.0]), 1.5), (np.array([-1.0, 0.0, 0.0]), 4.0),
              (np.array([1.0, 0.0, 0.0]), 5.0), (np.array([0.0, 0.0, 1.0]), 25.0)]
    z = np.full(r.shape[:2], np.inf)
    for n, d in planes:
        denom = r @ n
        with np.errstate(divide="ignore"):
            zp = np.where(denom > 1e-9, d / np.where(denom > 1e-9, denom, 1.0), np.inf)
        z = np.minimum(z, zp)
    return z


def analytic_flow(depth: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    h, w = depth.shape
    X = rays(h, w, K) * depth[..., None]
    Xp = X @ R.T + t
    u2 = K[0, 0] * Xp[..., 0] / Xp[..., 2] + K[0, 2]
    v2 = K[1, 1] * Xp[..., 1] / Xp[..., 2] + K[1, 2]
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    return np.stack((u2 - u, v2 - v), axis=0)


def to_t(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(a)).float()


def T_of(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


@pytest.mark.parametrize("h,w", [(128, 416), (192, 640), (352, 1216)])
def test_flow_fronto_plane_translation(h: int, w: int) -> None:
    K = kitti_like_K(h, w)
    Z, (tx, ty, tz) = 12.0, (0.4, -0.1, 1.2)
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    X, Y = (u - K[0, 2]) * Z / K[0, 0], (v - K[1, 2]) * Z / K[1, 1]
    expect_u = K[0, 0] * (X + tx) / (Z + tz) + K[0, 2] - u
    expect_v = K[1, 1] * (Y + ty) / (Z + tz) + K[1, 2] - v
    depth = to_t(np.full((1, 1, h, w), Z))
    T = to_t(T_of(np.eye(3), np.array([tx, ty, tz]))[None])
    flow = flow_from_depth_pose(depth, T, to_t(K[None]))
    assert flow.shape == (1, 2, h, w)
    assert np.abs(flow[0, 0].numpy() - expect_u).max() < 1e-2
    assert np.abs(flow[0, 1].numpy() - expect_v).max() < 1e-2


@pytest.mark.parametrize("h,w", [(128, 416), (192, 640), (352, 1216)])
def test_flow_box_scene_rotation_and_translation(h: int, w: int) -> None:
    K = kitti_like_K(h, w)
    depth = box_depth(rays(h, w, K))
    R, t = rot_y(math.radians(2.0)), np.array([0.15, 0.02, 0.9])
    expect = analytic_flow(depth, K, R, t)
    pose = to_t(np.array([[0.0, math.radians(2.0), 0.0, *t]]))
    flow = flow_from_depth_pose(to_t(depth[None, None]), pose_vec_to_mat(pose), to_t(K[None]))
    assert np.abs(flow[0].numpy() - expect).max() < 1e-2
    assert np.abs(expect).max() > 20  # the scene really moves


def test_flow_batch_of_different_poses() -> None:
    h, w = 32, 96
    K = kitti_like_K(h, w)
    depth = box_depth(rays(h, w, K))
    motions = [(rot_y(0.03), np.array([0.0, 0.0, 1.0])), (rot_y(-0.02), np.array([-0.3, 0.0, 0.5]))]
    Ts = to_t(np.stack([T_of(R, t) for R, t in motions]))
    flow = flow_from_depth_pose(to_t(np.stack([depth, depth])[:, None]), Ts, to_t(np.stack([K, K])))
    for i, (R, t) in enumerate(motions):
        assert np.abs(flow[i].numpy() - analytic_flow(depth, K, R, t)).max() < 1e-3


def test_backproject_project_roundtrip_and_values() -> None:
    h, w = 8, 12
    K = kitti_like_K(h, w)
    depth = np.random.default_rng(0).uniform(2, 30, (1, 1, h, w))
    pts = backproject(to_t(depth), to_t(K[None]))
    expect = rays(h, w, K) * depth[0, 0, ..., None]
    assert np.allclose(pts[0].permute(1, 2, 0).numpy(), expect, atol=1e-4)
    pix, z = project(pts, to_t(K[None]))
    v, u = np.mgrid[0:h, 0:w]
    assert np.allclose(pix[0, 0].numpy(), u, atol=1e-4) and np.allclose(pix[0, 1].numpy(), v, atol=1e-4)
    assert np.allclose(z[0, 0].numpy(), depth[0, 0], atol=1e-4)


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def test_rodrigues_matches_matrix_exponential() -> None:
    rng = np.random.default_rng(1)
    vecs = np.concatenate([rng.normal(size=(6, 3)) * 0.8, [[0.0, 0.0, 0.0], [1e-8, -2e-8, 0.0]]])
    R = axis_angle_to_matrix(torch.from_numpy(vecs)).numpy()
    for i, wv in enumerate(vecs):
        expect = torch.linalg.matrix_exp(torch.from_numpy(_skew(wv))).numpy()
        assert np.allclose(R[i], expect, atol=1e-10)
    # a rotation about y by a: the textbook matrix
    Ry = axis_angle_to_matrix(torch.tensor([[0.0, 0.3, 0.0]], dtype=torch.float64))[0].numpy()
    assert np.allclose(Ry, rot_y(0.3), atol=1e-12)


def test_rodrigues_gradient_finite_at_zero() -> None:
    w = torch.zeros(1, 3, dtype=torch.float64, requires_grad=True)
    axis_angle_to_matrix(w).sum().backward()
    assert torch.isfinite(w.grad).all()
    # d R / d w at 0 is the skew generator: sum of R's entries has zero derivative
    assert torch.allclose(w.grad, torch.zeros_like(w.grad))


def test_pose_inverse() -> None:
    vec = torch.tensor([[0.1, -0.2, 0.3, 1.0, -2.0, 0.5], [0.0, 0.0, 0.0, 0.0, 0.0, 3.0]], dtype=torch.float64)
    T = pose_vec_to_mat(vec)
    eye = torch.eye(4, dtype=torch.float64).expand(2, 4, 4)
    assert torch.allclose(invert_pose(T) @ T, eye, atol=1e-12)
    assert torch.allclose(T @ invert_pose(T), eye, atol=1e-12)
    assert torch.allclose(invert_pose(T)[1, :3, 3], torch.tensor([0.0, 0.0, -3.0], dtype=torch.float64))


def test_scale_intrinsics_matches_cv2_resize() -> None:
    """A Gaussian dot at the projection of a point, resized with cv2, sits where the scaled K
    projects the same point."""
    h, w = 64, 96
    K = kitti_like_K(h, w)
    P = np.array([0.7, -0.3, 5.0])
    u0, v0 = K[0, 0] * P[0] / P[2] + K[0, 2], K[1, 1] * P[1] / P[2] + K[1, 2]
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    img = np.exp(-((u - u0) ** 2 + (v - v0) ** 2) / (2 * 3.0 ** 2)).astype(np.float32)
    small = cv2.resize(img, (w // 2, h // 2), interpolation=cv2.INTER_AREA).astype(np.float64)
    vs, us = np.mgrid[0:h // 2, 0:w // 2]
    cu, cv_ = (small * us).sum() / small.sum(), (small * vs).sum() / small.sum()
    K2 = scale_intrinsics(torch.from_numpy(K), 0.5, 0.5).numpy()
    pu, pv = K2[0, 0] * P[0] / P[2] + K2[0, 2], K2[1, 1] * P[1] / P[2] + K2[1, 2]
    assert abs(cu - pu) < 0.02 and abs(cv_ - pv) < 0.02
    assert abs(K2[0, 2] - 0.5 * K[0, 2]) > 0.2  # the half-pixel term matters


def test_resize_flow_rescales_vectors() -> None:
    flow = torch.zeros(1, 2, 4, 6)
    flow[:, 0], flow[:, 1] = 1.5, -0.5
    up = resize_flow(flow, (8, 18))
    assert up.shape == (1, 2, 8, 18)
    assert torch.allclose(up[:, 0], torch.full((1, 8, 18), 4.5))
    assert torch.allclose(up[:, 1], torch.full((1, 8, 18), -1.0))
