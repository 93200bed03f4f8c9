"""Test helpers: an analytic driving scene for the segmentation tests (its flow is checked against
closed forms in ``tests/test_segmentation_scene.py``), and the label checks they share.

Camera at height ``cam_h`` above a flat road, between two infinitely tall facades at ``x = +-wall``
and a far plane; fronto-parallel boxes (cars, poles) stand in it and may move. The flow of every
pixel is the exact projection of its 3-D point under the camera motion (and the box's own motion):
piecewise smooth, with discontinuities only at box outlines.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Box:
    """A fronto-parallel rectangle ``x0..x1`` by ``y0..y1`` (m, camera t, y down) at depth ``z``;
    ``move``: its own displacement t -> t+1 in camera-t coordinates (m)."""

    x0: float
    x1: float
    y0: float
    y1: float
    z: float
    move: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass
class Scene:
    flow: np.ndarray            # (H, W, 2) float32
    K: np.ndarray               # (3, 3)
    masks: list[np.ndarray] = field(default_factory=list)  # (H, W) bool per box, visible in frame t


def rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def make_scene(h: int = 352, w: int = 1216, boxes: tuple[Box, ...] = (), forward: float = 1.0,
               yaw: float = 0.0, f: float | None = None, cam_h: float = 1.65, wall: float = 8.0,
               far: float = 300.0) -> Scene:
    """Exact forward flow of the scene for a camera moving ``forward`` m along z and turning by
    ``yaw`` rad about y; K has focal ``f`` (default 0.58 w) and the centre at ``(w/2, h/2)``."""
    f = 0.58 * w if f is None else f
    K = np.array([[f, 0.0, w / 2.0], [0.0, f, h / 2.0], [0.0, 0.0, 1.0]])
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    dx, dy = (u - K[0, 2]) / f, (v - K[1, 2]) / f          # ray (dx, dy, 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cands = [np.where(dy > 0, cam_h / dy, np.inf), np.where(dx > 0, wall / dx, np.inf),
                 np.where(dx < 0, -wall / dx, np.inf), np.full_like(dx, far)]
    z = np.minimum.reduce(cands)
    move = np.zeros((h, w, 3))
    masks = []
    for b in boxes:
        inside = (dx * b.z >= b.x0) & (dx * b.z <= b.x1) & (dy * b.z >= b.y0) & (dy * b.z <= b.y1) & (b.z < z)
        z = np.where(inside, b.z, z)
        move[inside] = b.move
        for m in masks:  # a nearer box hides the earlier ones where it is in front
            m &= ~inside
        masks.append(inside)
    P = np.stack([dx * z, dy * z, z], axis=-1) + move
    R = rot_y(yaw)
    P1 = P @ R.T + np.array([0.0, 0.0, -forward])
    u1 = f * P1[..., 0] / P1[..., 2] + K[0, 2]
    v1 = f * P1[..., 1] / P1[..., 2] + K[1, 2]
    flow = np.stack([u1 - u, v1 - v], axis=-1).astype(np.float32)
    return Scene(flow=flow, K=K, masks=masks)


OVERTAKING = Box(2.0, 4.0, 0.15, 1.65, 8.0, move=(0.0, 0.0, 1.5))      # right lane, faster than us
CROSSING = Box(-4.0, -1.5, 0.15, 1.65, 15.0, move=(1.0, 0.0, 0.0))     # crosses left to right
POLE = Box(-3.0, -2.7, -1.0, 1.65, 6.0)                                 # static, near



def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


def best_iou(labels: np.ndarray, mask: np.ndarray) -> tuple[int, float]:
    """The label whose region overlaps ``mask`` best, and that IoU."""
    scores = [iou(labels == r, mask) for r in range(int(labels.max()) + 1)]
    return int(np.argmax(scores)), max(scores)


def assert_valid_labels(labels: np.ndarray, shape: tuple[int, int]) -> None:
    """uint8, every pixel labelled, labels exactly 0..k, areas non-increasing (0 = largest)."""
    assert labels.dtype == np.uint8 and labels.shape == shape
    present = np.unique(labels)
    np.testing.assert_array_equal(present, np.arange(present.size))
    area = np.bincount(labels.ravel())
    assert (np.diff(area) <= 0).all(), area
