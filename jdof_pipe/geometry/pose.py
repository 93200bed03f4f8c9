"""Rigid poses: axis-angle + translation vectors to 4x4 matrices (Rodrigues), and inverses."""

from __future__ import annotations

import torch
from torch import Tensor


def skew(w: Tensor) -> Tensor:
    """Cross-product matrix ``[w]_x``: w ``(B, 3)`` -> ``(B, 3, 3)``."""
    zero = torch.zeros_like(w[:, 0])
    wx, wy, wz = w.unbind(dim=1)
    return torch.stack((zero, -wz, wy, wz, zero, -wx, -wy, wx, zero), dim=1).reshape(-1, 3, 3)


def axis_angle_to_matrix(axis_angle: Tensor, eps: float = 1e-6) -> Tensor:
    """Rodrigues' formula: axis-angle ``(B, 3)`` (direction = axis, norm = angle in radians) -> R ``(B, 3, 3)``.

    ``R = I + sin(t)/t [w]_x + (1 - cos(t))/t^2 [w]_x^2`` with t = |w|; below ``eps`` the Taylor
    coefficients (1 - t^2/6, 1/2 - t^2/24) are used so gradients stay finite at zero rotation.
    """
    theta2 = (axis_angle * axis_angle).sum(dim=1)
    small = theta2 < eps * eps
    theta2_safe = torch.where(small, torch.ones_like(theta2), theta2)
    theta = theta2_safe.sqrt()
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2_safe)
    k = skew(axis_angle)
    eye = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device).expand_as(k)
    return eye + a[:, None, None] * k + b[:, None, None] * (k @ k)


def pose_vec_to_mat(pose: Tensor) -> Tensor:
    """``(B, 6)`` [axis-angle (3), translation (3)] -> T ``(B, 4, 4)`` with ``X' = R X + t``."""
    b = pose.shape[0]
    T = torch.zeros(b, 4, 4, dtype=pose.dtype, device=pose.device)
    T[:, :3, :3] = axis_angle_to_matrix(pose[:, :3])
    T[:, :3, 3] = pose[:, 3:]
    T[:, 3, 3] = 1.0
    return T


def invert_pose(T: Tensor) -> Tensor:
    """Inverse of rigid transforms ``(B, 4, 4)``: ``[R^T, -R^T t]``."""
    R = T[:, :3, :3]
    t = T[:, :3, 3:]
    Rt = R.transpose(1, 2)
    out = torch.zeros_like(T)
    out[:, :3, :3] = Rt
    out[:, :3, 3:] = -Rt @ t
    out[:, 3, 3] = 1.0
    return out
