"""Robust fit of the dominant (camera) motion to a flow field.

A static scene point at pixel x lands at ``x' = h + beta * g`` in the next frame, where
``h = K R K^-1 x`` (the point at infinite depth, rotation only), ``g = (K t)_xy - t_z * h`` and
``beta = 1 / Z' > 0`` (Z' the point's depth in frame t+1, t of unit length). ``(R, t)`` comes from
``cv2.findEssentialMat`` (RANSAC) on a grid of flow correspondences and ``cv2.recoverPose`` (the
cheirality check picks the sign of t), unless a rotation alone (``cv2.findHomography``, projected
onto a rotation) explains as many correspondences: a still or purely turning camera. OpenCV's
RANSAC draws from a fixed seed, so the fit is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


ESSENTIAL_MARGIN = 1.1


@dataclass(frozen=True)
class EgoMotion:
    """Camera motion t -> t+1: R ``(3, 3)``, t ``(3,)`` unit length (zeros when the camera did not
    translate), K ``(3, 3)``; inlier_fraction: the share of the sampled correspondences the model
    explains within the RANSAC threshold."""

    R: np.ndarray
    t: np.ndarray
    K: np.ndarray
    inlier_fraction: float


def guess_intrinsics(h: int, w: int) -> np.ndarray:
    """A KITTI-like pinhole for an ``h x w`` image: f = 0.58 w (KITTI: 721 px at 1242), centred."""
    f = 0.58 * w
    return np.array([[f, 0.0, w / 2.0], [0.0, f, h / 2.0], [0.0, 0.0, 1.0]])


def sample_correspondences(flow: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel centres on a ``step`` grid and where the flow moves them: two ``(N, 2)`` float64."""
    h, w = flow.shape[:2]
    ys, xs = np.mgrid[step // 2:h:step, step // 2:w:step]
    p1 = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64)
    p2 = p1 + flow[ys.ravel(), xs.ravel()].astype(np.float64)
    return p1, p2


def _rotation_fit(p1: np.ndarray, p2: np.ndarray, K: np.ndarray, ransac_px: float) -> np.ndarray:
    """The rotation ``R`` whose ``K R K^-1`` best maps p1 to p2: RANSAC homography, then the nearest
    rotation (SVD); identity when no homography is found."""
    # few iterations: when a rotation is the right model nearly every sample is an inlier
    Hm, _ = cv2.findHomography(p1, p2, cv2.RANSAC, ransac_px, maxIters=200)
    if Hm is None:
        return np.eye(3)
    U, _, Vt = np.linalg.svd(np.linalg.inv(K) @ Hm @ K)
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt


def _rotation_inliers(p1: np.ndarray, p2: np.ndarray, K: np.ndarray, R: np.ndarray,
                      px: float) -> np.ndarray:
    """Bool ``(N,)``: correspondences the rotation alone maps within ``px``."""
    h = np.c_[p1, np.ones(len(p1))] @ (K @ R @ np.linalg.inv(K)).T
    return np.linalg.norm(h[:, :2] / h[:, 2:] - p2, axis=1) < px


def fit_egomotion(flow: np.ndarray, K: np.ndarray, step: int = 16, ransac_px: float = 1.0) -> EgoMotion:
    """Fit (R, t) of the dominant motion of ``flow`` ``(H, W, 2)`` float32 with intrinsics ``K``.

    Two models compete on a ``step`` grid of correspondences: a rotation only (camera turning or
    still: ``t = 0``) and an essential matrix (rotation and translation). The essential matrix
    wins only when it explains :data:`ESSENTIAL_MARGIN` times as many correspondences within
    ``ransac_px``: under a pure rotation every translation direction fits, and its two extra
    degrees of freedom always fit noise a little better.
    """
    step = max(1, min(step, min(flow.shape[:2]) // 8))  # at least an 8 x 8 grid on small images
    p1, p2 = sample_correspondences(flow, step)
    K = np.asarray(K, np.float64)
    R_rot = _rotation_fit(p1, p2, K, ransac_px)
    rot_inl = int(np.count_nonzero(_rotation_inliers(p1, p2, K, R_rot, ransac_px)))
    try:
        E, mask = cv2.findEssentialMat(p1, p2, K, method=cv2.RANSAC, prob=0.999, threshold=ransac_px)
    except cv2.error:  # degenerate input (e.g. no parallax at all)
        E = None
    if E is not None and E.shape == (3, 3):
        ess_inl = int(np.count_nonzero(mask))  # epipolar inliers, far points included
        if ess_inl > ESSENTIAL_MARGIN * rot_inl:
            _, R, t, _ = cv2.recoverPose(E, p1, p2, K, mask=mask.copy())
            return EgoMotion(R=R, t=t.ravel(), K=K, inlier_fraction=ess_inl / len(p1))
    return EgoMotion(R=R_rot, t=np.zeros(3), K=K, inlier_fraction=rot_inl / len(p1))
