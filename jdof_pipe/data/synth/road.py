"""The street's centreline and its road coordinates ``(s, d)``.

World frame: x right, y down, z forward at the start of the street; the ground is the plane
``y = 0``. The centreline starts at the origin heading +z and has constant curvature ``k``
(1/m, > 0 turns right, 0 = straight). Road coordinates: ``s`` = arc length along the centreline,
``d`` = signed lateral offset (> 0 to the right). Curves ``d = const`` are circles about the turn
centre ``C = (1/k, 0)`` (lines when straight); curves ``s = const`` are radial lines through ``C``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Road:
    """``curvature`` 1/m; ``s_ref`` centres the angle branch (road coordinates are unambiguous
    within half a turn of it)."""

    curvature: float
    s_ref: float = 0.0

    @property
    def straight(self) -> bool:
        return self.curvature == 0.0

    @property
    def centre(self) -> np.ndarray:
        """Turn centre ``(x, z)`` (only meaningful when curved)."""
        return np.array([1.0 / self.curvature, 0.0]) if not self.straight else np.array([np.inf, 0.0])

    def heading(self, s: np.ndarray | float) -> np.ndarray | float:
        """Direction angle psi of the centreline at ``s``: tangent ``(sin psi, cos psi)`` in (x, z)."""
        return self.curvature * np.asarray(s, dtype=np.float64)

    def to_world(self, s: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Road coordinates -> world ``(x, z)`` on the ground."""
        s, d = np.asarray(s, dtype=np.float64), np.asarray(d, dtype=np.float64)
        if self.straight:
            return d + 0.0 * s, s + 0.0 * d
        k = self.curvature
        phi = k * s
        rho = 1.0 / k - d
        return 1.0 / k - rho * np.cos(phi), rho * np.sin(phi)

    def to_road(self, x: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World ``(x, z)`` -> road coordinates ``(s, d)``."""
        x, z = np.asarray(x, dtype=np.float64), np.asarray(z, dtype=np.float64)
        if self.straight:
            return z + 0.0 * x, x + 0.0 * z
        k = self.curvature
        sg = 1.0 if k > 0 else -1.0
        qx, qz = x - 1.0 / k, z
        phi = np.arctan2(sg * qz, -sg * qx)
        ref = k * self.s_ref
        phi = ref + np.mod(phi - ref + np.pi, 2.0 * np.pi) - np.pi
        rho = sg * np.hypot(qx, qz)
        return phi / k, 1.0 / k - rho

    def tangent(self, s: np.ndarray) -> np.ndarray:
        """Unit world tangent ``(..., 3)`` (y = 0) at ``s``."""
        psi = self.heading(s)
        return np.stack([np.sin(psi), np.zeros_like(psi), np.cos(psi)], axis=-1)

    def normal(self, s: np.ndarray) -> np.ndarray:
        """Unit world right-hand normal ``(..., 3)`` (direction of increasing d) at ``s``."""
        psi = self.heading(s)
        return np.stack([np.cos(psi), np.zeros_like(psi), -np.sin(psi)], axis=-1)

    def frame(self, s: float, d: float, yaw: float = 0.0, y: float = 0.0) -> np.ndarray:
        """4x4 object-to-world pose at road ``(s, d)``: local z along the road heading + ``yaw``
        (about the down axis), local x to its right, local y down; origin at height ``y``."""
        x, z = self.to_world(np.float64(s), np.float64(d))
        return pose_from_yaw(float(self.heading(s)) + yaw, np.array([float(x), y, float(z)]))


def yaw_matrix(psi: float) -> np.ndarray:
    """Rotation about the down (y) axis taking local z to ``(sin psi, 0, cos psi)``."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def pose_from_yaw(psi: float, position: np.ndarray) -> np.ndarray:
    """4x4 pose with rotation :func:`yaw_matrix` and translation ``position (3,)``."""
    m = np.eye(4)
    m[:3, :3] = yaw_matrix(psi)
    m[:3, 3] = position
    return m
