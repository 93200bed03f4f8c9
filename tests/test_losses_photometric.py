"""The bilateral per-region photometric loss and flow synthesis on an analytic two-body scene.

A tilted textured plane is cut along the plane coordinate a = A0: the left part is static, the
right part (a "car") slides and turns within the plane between frames. Both frames, their depths
and their region labels are ray-traced here in float64 NumPy, independently of jdof_pipe.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import torch

from jdof_pipe.geometry import flow_from_depth_pose
from jdof_pipe.losses import (build_region_batch, flow_photometric_loss, masks_from_labels,
                              region_photometric_loss, synthesize_flow)


H, W = 48, 160
K = np.array([[0.58 * W, 0, 0.5 * W], [0, 1.92 * H, 0.5 * H], [0, 0, 1]], dtype=np.float64)
N0 = np.array([0.1, -0.3, 1.0]) / np.linalg.norm([0.1, -0.3, 1.0])
D0, A0 = 9.0, 1.0
E1 = np.cross([0.0, 1.0, 0.0], N0); E1 /= np.linalg.norm(E1)
E2 = np.cross(N0, E1)


def rot(axis: np.ndarray, a: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return math.cos(a) * np.eye(3) + math.sin(a) * kx + (1 - math.cos(a)) * np.outer(k, k)


def rays() -> np.ndarray:
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    return np.stack(((u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)), axis=-1)


def plane_coords(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (X - D0 * N0) @ E1, (X - D0 * N0) @ E2


def texture(X: np.ndarray) -> np.ndarray:
    a, b = plane_coords(X)
    return np.stack([0.5 + 0.2 * np.sin(1.1 * a + 0.3) * np.cos(0.8 * b),
                     0.5 + 0.2 * np.cos(0.6 * a - 0.9 * b),
                     0.5 + 0.15 * np.sin(0.7 * a + 1.0 * b + 1.0) + 0.1 * np.cos(1.7 * b)])


def intersect(Rc: np.ndarray, tc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rays of a camera with X_cam = Rc X_body + tc against the body's plane: depth and body points."""
    n = Rc @ N0
    z = (D0 + n @ tc) / (rays() @ n)
    Xb = (rays() * z[..., None] - tc) @ Rc
    return z, Xb


def render(Rc: np.ndarray, tc: np.ndarray, Rm: np.ndarray, tm: np.ndarray):
    """Image (3, H, W), depth (H, W), labels (H, W) (0 static, 1 car, -1 nothing)."""
    z0, X0 = intersect(Rc, tc)
    z1, X1 = intersect(Rc @ Rm, Rc @ tm + tc)
    ok0 = (plane_coords(X0)[0] < A0) & (z0 > 0)
    ok1 = (plane_coords(X1)[0] >= A0) & (z1 > 0)
    use1 = ok1 & (~ok0 | (z1 < z0))
    labels = np.where(use1, 1, np.where(ok0, 0, -1))
    z = np.where(use1, z1, np.where(ok0, z0, 1.0))
    img = np.where(use1, texture(X1), np.where(ok0, texture(X0), 0.0))
    return img, z, labels


R_EGO, T_EGO = rot(np.array([0.0, 1.0, 0.0]), math.radians(1.0)), np.array([0.1, 0.0, 0.5])
R_CAR, T_CAR = rot(N0, math.radians(2.0)), 0.9 * E1   # in-plane: turns about the plane's normal


def T_of(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


@functools.lru_cache(maxsize=1)
def scene():
    img_t, z_t, lab_t = render(np.eye(3), np.zeros(3), np.eye(3), np.zeros(3))
    img_t1, z_t1, lab_t1 = render(R_EGO, T_EGO, R_CAR, T_CAR)
    T_static = T_of(R_EGO, T_EGO)
    T_car = T_of(R_EGO @ R_CAR, R_EGO @ T_CAR + T_EGO)
    f = lambda a: torch.from_numpy(np.ascontiguousarray(a)).float()
    return (f(img_t[None]), f(img_t1[None]), f(z_t[None, None]), f(z_t1[None, None]),
            torch.from_numpy(lab_t[None]), torch.from_numpy(lab_t1[None]), T_static, T_car)


def erode(masks: torch.Tensor, px: int = 2) -> torch.Tensor:
    """Shrink masks (B, R, H, W) by px: SSIM's 3x3 window and bilinear taps straddle region
    borders, where the other body's motion (or the uncovered gap) legitimately shows up."""
    return 1.0 - torch.nn.functional.max_pool2d(1.0 - masks, 2 * px + 1, stride=1, padding=px)


def region_losses(T_regions: list[np.ndarray], depth_scale: float = 1.0) -> torch.Tensor:
    img_t, img_t1, z_t, z_t1, lab_t, lab_t1, _, _ = scene()
    rb = build_region_batch(img_t, img_t1, erode(masks_from_labels(lab_t, 2)),
                            erode(masks_from_labels(lab_t1, 2)))
    assert rb.region_index.tolist() == [0, 1]
    T_fwd = torch.from_numpy(np.stack(T_regions)).float()
    T_bwd = torch.linalg.inv(T_fwd)
    n = 2
    return region_photometric_loss(img_t.expand(n, -1, -1, -1), img_t1.expand(n, -1, -1, -1),
                                   depth_scale * z_t.expand(n, -1, -1, -1), depth_scale * z_t1.expand(n, -1, -1, -1),
                                   T_fwd, T_bwd, torch.from_numpy(np.stack([K, K])).float(),
                                   rb.masks_t, rb.masks_t1)


def test_scene_has_two_regions() -> None:
    *_, lab_t, lab_t1, _, _ = scene()
    assert 0.2 < (lab_t == 1).float().mean() < 0.8 and (lab_t == 0).any()
    assert (lab_t1 == -1).any()  # the car slid away and uncovered a gap


def test_loss_vanishes_with_each_regions_own_pose() -> None:
    *_, T_static, T_car = scene()
    loss = region_losses([T_static, T_car])
    assert loss.shape == (2,) and (loss < 1e-3).all()
    wrong = region_losses([T_static, T_static])   # the car treated as static
    assert wrong[0] < 1e-3 and wrong[1] > 100 * loss[1] and wrong[1] > 0.05


def test_loss_grows_monotonically_away_from_true_depth_scale() -> None:
    *_, T_static, T_car = scene()
    scales = [0.7, 0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.2, 1.35]
    losses = [region_losses([T_static, T_car], s).sum().item() for s in scales]
    i = scales.index(1.0)
    assert losses[i] < 1e-3
    assert all(a > b for a, b in zip(losses[:i], losses[1:i + 1]))
    assert all(a < b for a, b in zip(losses[i:-1], losses[i + 1:]))


def test_loss_grows_monotonically_away_from_true_translation() -> None:
    *_, T_static, T_car = scene()
    offsets = [-0.3, -0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2, 0.3]
    losses = []
    for dx in offsets:
        T = T_static.copy()
        T[0, 3] += dx
        losses.append(region_losses([T, T_car])[0].item())
    i = offsets.index(0.0)
    assert all(a > b for a, b in zip(losses[:i], losses[1:i + 1]))
    assert all(a < b for a, b in zip(losses[i:-1], losses[i + 1:]))


def test_synthesized_flow_composites_region_motions() -> None:
    img_t, img_t1, z_t, _, lab_t, _, T_static, T_car = scene()
    X = rays() * z_t[0, 0].double().numpy()[..., None]
    Xs = X @ R_EGO.T + T_EGO                                       # static points
    Xc = (X @ R_CAR.T + T_CAR) @ R_EGO.T + T_EGO                   # car points, moved then seen
    Xp = np.where((lab_t[0].numpy() == 1)[..., None], Xc, Xs)
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    expect = np.stack((K[0, 0] * Xp[..., 0] / Xp[..., 2] + K[0, 2] - u, K[1, 1] * Xp[..., 1] / Xp[..., 2] + K[1, 2] - v))
    masks = masks_from_labels(lab_t, 2)[0].unsqueeze(1)
    # the car item is given the wrong depth outside its mask: the mask must cut it away
    depth = torch.cat((z_t, torch.where(masks[1:] > 0, z_t, torch.full_like(z_t, 0.5))))
    poses = torch.from_numpy(np.stack([T_static, T_car])).float()
    flow = synthesize_flow(depth, poses, torch.from_numpy(np.stack([K, K])).float(), masks,
                           torch.tensor([0, 0]), 1)
    assert np.abs(flow[0].numpy() - expect).max() < 1e-2
    car = lab_t[0].numpy() == 1
    assert np.abs(expect[0][car].mean() - expect[0][~car].mean()) > 3  # the two motions differ


def test_flow_photometric_loss_at_true_flow_is_small() -> None:
    img_t, img_t1, z_t, _, lab_t, _, T_static, _ = scene()
    # everything treated as static: where the car moved the loss is large; on the static part ~0
    static = (lab_t == 0).unsqueeze(1)
    flow = flow_from_depth_pose(z_t, torch.from_numpy(T_static[None]).float(), torch.from_numpy(K[None]).float())
    full = flow_photometric_loss(img_t, img_t1, flow)
    flow_zero = flow_photometric_loss(img_t, img_t1, torch.zeros_like(flow))
    only_static = flow_photometric_loss(img_t * static, img_t1 * static, flow * static)
    assert full < flow_zero and only_static < flow_zero
