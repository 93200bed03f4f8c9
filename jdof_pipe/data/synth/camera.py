"""Intrinsics and the ego camera's trajectory.

Pixel convention (DESIGN §4): the centre of pixel ``(u, v)`` is at ``x = u, y = v``; the image
spans ``[-0.5, W - 0.5]``. Normalised intrinsics ``(fx/W, fy/H, cx', cy')`` put the principal
point at ``cx = cx' W - 0.5`` (``cx'`` measured edge to edge, as when a calibrated image is resized).

Poses: ``cam_to_world[i]`` is 4x4 (camera i -> world); ``T_i = inv(cam_to_world[i+1]) @
cam_to_world[i]`` maps camera i coordinates to camera i+1 coordinates (DESIGN §4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jdof_pipe.data.synth.road import Road, yaw_matrix


def intrinsics(width: int, height: int, norm: tuple[float, float, float, float]) -> np.ndarray:
    """K ``(3, 3)`` from normalised ``(fx/W, fy/H, cx', cy')`` (see the module docstring)."""
    fxn, fyn, cxn, cyn = norm
    return np.array([[fxn * width, 0.0, cxn * width - 0.5],
                     [0.0, fyn * height, cyn * height - 0.5],
                     [0.0, 0.0, 1.0]])


def rot_x(a: float) -> np.ndarray:
    """Rotation about the camera x axis (positive tilts the view down)."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_z(a: float) -> np.ndarray:
    """Rotation about the optical (z) axis."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def relative_poses(cam_to_world: np.ndarray) -> np.ndarray:
    """``(F, 4, 4)`` camera-to-world -> ``(F-1, 4, 4)`` T_i (camera i -> camera i+1)."""
    return np.linalg.inv(cam_to_world[1:]) @ cam_to_world[:-1]


def offset_camera(cam_to_world: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Poses of a rigidly mounted second camera whose coordinates are ``X + offset`` for a point
    at ``X`` in the first camera (e.g. KITTI cam 3 vs cam 2): ``(..., 4, 4)``."""
    m = np.eye(4)
    m[:3, 3] = -np.asarray(offset, dtype=np.float64)
    return cam_to_world @ m


@dataclass(frozen=True)
class EgoMotion:
    """The ego car's path in road coordinates: speed oscillating about ``v_mean`` (braking and
    accelerating), lateral drift about ``lane`` (lane keeping), small pitch/roll (suspension)."""

    s0: float
    v_mean: float
    v_amp: float
    v_omega: float
    v_phase: float
    lane: float
    d_amp: float
    d_omega: float
    d_phase: float
    pitch0: float
    pitch_amp: float
    roll_amp: float
    body_omega: float
    height: float

    @staticmethod
    def sample(rng: np.random.Generator, speed: tuple[float, float], duration: float, lane: float,
               height: float) -> "EgoMotion":
        v_mean = rng.uniform(*speed)
        return EgoMotion(
            s0=0.0, v_mean=v_mean, v_amp=rng.uniform(0.12, 0.35) * v_mean,
            v_omega=2 * np.pi / (max(duration, 0.1) * rng.uniform(0.8, 2.5)), v_phase=rng.uniform(0, 2 * np.pi),
            lane=lane, d_amp=rng.uniform(0.0, 0.3), d_omega=2 * np.pi / rng.uniform(3.0, 8.0),
            d_phase=rng.uniform(0, 2 * np.pi), pitch0=rng.uniform(-0.01, 0.01),
            pitch_amp=rng.uniform(0.0, 0.005), roll_amp=rng.uniform(0.0, 0.003),
            body_omega=2 * np.pi / rng.uniform(0.7, 1.5), height=height,
        )

    def s(self, t: np.ndarray) -> np.ndarray:
        """Centreline arc length at times ``t`` (s)."""
        t = np.asarray(t, dtype=np.float64)
        return self.s0 + self.v_mean * t + self.v_amp / self.v_omega * (
            np.sin(self.v_omega * t + self.v_phase) - np.sin(self.v_phase))

    def speed(self, t: np.ndarray) -> np.ndarray:
        return self.v_mean + self.v_amp * np.cos(self.v_omega * np.asarray(t, dtype=np.float64) + self.v_phase)

    def d(self, t: np.ndarray) -> np.ndarray:
        return self.lane + self.d_amp * np.sin(self.d_omega * np.asarray(t, dtype=np.float64) + self.d_phase)

    def cam_to_world(self, road: Road, times: np.ndarray) -> np.ndarray:
        """``(F, 4, 4)`` camera poses at ``times``: heading along the path, then pitch and roll."""
        times = np.asarray(times, dtype=np.float64)
        s, d = self.s(times), self.d(times)
        dd = self.d_amp * self.d_omega * np.cos(self.d_omega * times + self.d_phase)
        ds = self.speed(times) * (1.0 - road.curvature * d)
        x, z = road.to_world(s, d)
        out = np.zeros((len(times), 4, 4))
        for i, t in enumerate(times):
            psi = float(road.heading(s[i]) + np.arctan2(dd[i], ds[i]))
            pitch = self.pitch0 + self.pitch_amp * np.sin(self.body_omega * t)
            roll = self.roll_amp * np.sin(0.7 * self.body_omega * t + 1.0)
            out[i, :3, :3] = yaw_matrix(psi) @ rot_x(pitch) @ rot_z(roll)
            out[i, :3, 3] = (x[i], -self.height, z[i])
            out[i, 3, 3] = 1.0
        return out
