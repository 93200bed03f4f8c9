"""Screen-space culling: which rays of a set can hit a primitive, from its world bounding box.

A ray set is either the full pixel grid (fast path: index arithmetic over the box's pixel
rectangle) or scattered pixel coordinates (bucketed by row once, so a box costs its row band).
"""

from __future__ import annotations

import numpy as np

NEAR = 0.05  # m: a box reaching closer than this to the image plane is tested against every ray


class Culler:
    """Rays through pixel coordinates ``u, v (N,)`` of a camera ``cam_to_world (4, 4)``, ``K (3, 3)``;
    ``grid = (H, W)`` when they are the full grid in row-major order."""

    def __init__(self, cam_to_world: np.ndarray, K: np.ndarray, u: np.ndarray, v: np.ndarray,
                 grid: tuple[int, int] | None) -> None:
        self.world_to_cam = np.linalg.inv(cam_to_world)
        self.K = K
        self.u, self.v = u, v
        self.grid = grid
        self.n = len(u)
        if grid is None:
            rows = np.floor(v).astype(np.int64)
            self.order = np.argsort(rows, kind="stable")
            self.sorted_rows = rows[self.order]

    def select(self, corners: np.ndarray) -> np.ndarray | None:
        """Ray indices whose pixel lies in the projection of world points ``corners (M, 3)``
        (their convex hull's bounding rectangle, padded by 1 px); ``None`` = every ray."""
        cam = corners @ self.world_to_cam[:3, :3].T + self.world_to_cam[:3, 3]
        z = cam[:, 2]
        if np.all(z <= NEAR):
            return np.zeros(0, dtype=np.int64)
        if np.any(z <= NEAR):
            return None
        px = cam[:, 0] / z * self.K[0, 0] + self.K[0, 2]
        py = cam[:, 1] / z * self.K[1, 1] + self.K[1, 2]
        u0, u1 = np.floor(px.min()) - 1, np.ceil(px.max()) + 1
        v0, v1 = np.floor(py.min()) - 1, np.ceil(py.max()) + 1
        if self.grid is not None:
            h, w = self.grid
            c0, c1 = int(max(u0, 0)), int(min(u1, w - 1))
            r0, r1 = int(max(v0, 0)), int(min(v1, h - 1))
            if c0 > c1 or r0 > r1:
                return np.zeros(0, dtype=np.int64)
            rows = np.arange(r0, r1 + 1, dtype=np.int64)[:, None] * w
            return (rows + np.arange(c0, c1 + 1, dtype=np.int64)[None, :]).ravel()
        lo = np.searchsorted(self.sorted_rows, v0, side="left")
        hi = np.searchsorted(self.sorted_rows, v1, side="right")
        cand = self.order[lo:hi]
        uc = self.u[cand]
        return np.sort(cand[(uc >= u0) & (uc <= u1)])


def box_corners(lo: np.ndarray, hi: np.ndarray, pose: np.ndarray | None = None) -> np.ndarray:
    """The 8 corners ``(8, 3)`` of the box ``[lo, hi]``, optionally mapped through ``pose (4, 4)``."""
    c = np.array([[lo[0] if i & 1 else hi[0], lo[1] if i & 2 else hi[1], lo[2] if i & 4 else hi[2]]
                  for i in range(8)], dtype=np.float64)
    if pose is not None:
        c = c @ pose[:3, :3].T + pose[:3, 3]
    return c
