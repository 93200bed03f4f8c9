"""Car paint, glass, wheels and lights as functions of the point in car coordinates.

Faces (``face = 2 * axis + side``; axis 0 = x sides, 1 = y top/bottom, 2 = z front/back; side 1 =
the high end, so face 5 is the front): a side face uses coordinates ``(z, height)``, top and bottom
``(x, z)``, front and back ``(x, height)``; ``w1, w2`` are the footprints along those two. Baked
light: top 1.0, sides 0.85, front/back 0.75.
"""

from __future__ import annotations

import numpy as np

from jdof_pipe.data.synth.noise import disk, fbm2, mix, pulse

GLASS = np.array([0.09, 0.11, 0.14], dtype=np.float32)
TYRE = np.array([0.05, 0.05, 0.05], dtype=np.float32)
HUB = np.array([0.55, 0.56, 0.58], dtype=np.float32)
HEAD = np.array([0.95, 0.95, 0.86], dtype=np.float32)
TAIL = np.array([0.75, 0.06, 0.05], dtype=np.float32)
DARK = np.array([0.08, 0.08, 0.09], dtype=np.float32)
PLATE = np.array([0.92, 0.92, 0.90], dtype=np.float32)
FACE_LIGHT = np.array([0.85, 0.85, 1.0, 1.0, 0.75, 0.75], dtype=np.float32)


def face_coords(q: np.ndarray, face: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two in-face coordinates of car-frame points ``q (N, 3)`` (height = -y)."""
    axis = face // 2
    c1 = np.where(axis == 0, q[:, 2], q[:, 0])
    c2 = np.where(axis == 1, q[:, 2], -q[:, 1])
    return c1, c2


def face_axes(face: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Car-frame normal and the two coordinate axes of each face, ``(N, 3)`` each."""
    eye = np.eye(3)
    axis = face // 2
    a1 = np.where((axis == 0)[:, None], eye[2], eye[0])
    a2 = np.where((axis == 1)[:, None], eye[2], eye[1])
    return eye[axis], a1, a2


def car(q: np.ndarray, face: np.ndarray, cabin: np.ndarray, w1: np.ndarray, w2: np.ndarray,
        color: np.ndarray, seed: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Colour ``(N, 3)`` of car points ``q (N, 3)``; ``cabin (N,)`` bool; ``color (N, 3)``,
    ``seed (N,)`` and ``boxes (N, 2, 2, 3)`` (body, cabin ``[lo, hi]``) per point's car."""
    c1, c2 = face_coords(q, face)
    w = np.maximum(w1, w2)
    axis = face // 2
    flake = np.zeros(len(q), dtype=np.float32)
    for s in np.unique(seed):  # per-car noise seed
        m = seed == s
        flake[m] = fbm2(c1[m], c2[m], w[m], int(s), [(0.7, 0.03), (0.18, 0.03), (0.05, 0.04)])
    out = color * (1.0 + flake)[:, None]
    body_lo, body_hi = boxes[:, 0, 0], boxes[:, 0, 1]
    cab_lo, cab_hi = boxes[:, 1, 0], boxes[:, 1, 1]
    half_l, half_w = body_hi[:, 2], body_hi[:, 0]
    top_body = -body_lo[:, 1]
    side = (axis == 0) & ~cabin
    trim = (pulse(c2, 0.18, 0.32, w2) * 0.45 + pulse(c2, top_body - 0.3, top_body - 0.27, w2) * 0.5
            + pulse(c1, 0.15 * half_l, 0.15 * half_l + 0.025, w1) * 0.5
            + pulse(c1, -0.35 * half_l, -0.35 * half_l + 0.025, w1) * 0.5)
    out = out * (1.0 - np.where(side, trim, 0.0))[:, None]
    for zc in (0.62, -0.62):
        dist = np.hypot(c1 - zc * half_l, c2 - 0.33)
        out = mix(out, TYRE, np.where(side, disk(dist, 0.33, w), 0.0))
        out = mix(out, HUB, np.where(side, disk(dist, 0.16, w), 0.0))
    ends = (axis == 2) & ~cabin
    front = ends & (face == 5)
    lamp_x = pulse(np.abs(c1), 0.55 * half_w, 0.9 * half_w, w1)
    out = mix(out, HEAD, np.where(front, lamp_x * pulse(c2, top_body - 0.3, top_body - 0.15, w2), 0.0))
    out = mix(out, DARK, np.where(front, pulse(c1, -0.45, 0.45, w1) * pulse(c2, 0.42, top_body - 0.32, w2), 0.0))
    out = mix(out, DARK * 2, np.where(ends, pulse(c2, 0.18, 0.36, w2), 0.0))
    back = ends & (face == 4)
    out = mix(out, TAIL, np.where(back, lamp_x * pulse(c2, top_body - 0.28, top_body - 0.12, w2), 0.0))
    out = mix(out, PLATE, np.where(back, pulse(c1, -0.26, 0.26, w1) * pulse(c2, 0.44, 0.56, w2), 0.0))
    top_cab = -cab_lo[:, 1]
    mid = 0.5 * (cab_lo[:, 2] + cab_hi[:, 2])
    glass_side = pulse(c2, top_body + 0.08, top_cab - 0.08, w2) * \
        pulse(c1, cab_lo[:, 2] + 0.12, cab_hi[:, 2] - 0.12, w1)
    glass_side *= 1.0 - pulse(c1, mid - 0.06, mid + 0.06, w1)  # B pillar
    glass_end = pulse(c2, top_body + 0.06, top_cab - 0.08, w2) * \
        pulse(c1, cab_lo[:, 0] + 0.12, cab_hi[:, 0] - 0.12, w1)
    glass = np.where(axis == 0, glass_side, np.where(axis == 2, glass_end, 0.0)) * cabin
    reflect = fbm2(c1, c2, w, 77, [(1.2, 0.25), (0.3, 0.15)])
    out = mix(out, GLASS * (1.0 + reflect)[:, None], glass.astype(np.float32))
    return out * FACE_LIGHT[face][:, None]
