"""A ground-truth object's *independent* motion: how far its flow is from a static point's.

A static scene point at pixel x with depth Z moves by ``static_flow(Z, T, K)[x]`` from frame t to
t+1 (camera t -> t+1 pose ``T``); a moving car's GT flow differs from that by its own motion,
projected. ``independent_motion`` is that difference in px, per pixel. It is what a flow field
can show of a car's motion at all: a car that keeps its distance and bearing (a lead car at the
ego speed) moves like the camera and scores about 0 px here whatever it does in the world.

Sky and far pixels (KITTI depth PNG value 0) are treated as a point at ``far`` metres (rotation
only); cars always have a finite depth in the synthetic world.
"""

from __future__ import annotations

import numpy as np
import torch

from jdof_pipe.geometry.flow import flow_from_depth_pose

FAR = 1e6  # m: where a pixel without depth (sky) is put


def static_flow(depth: np.ndarray, T: np.ndarray, K: np.ndarray, far: float = FAR) -> np.ndarray:
    """Flow a static point at each pixel's depth would have, t -> t+1.

    depth ``(H, W)`` m (0 = none: put at ``far``), T ``(4, 4)`` or ``(3, 4)`` camera t -> t+1,
    K ``(3, 3)`` -> ``(H, W, 2)`` float32 (u, v) px. Computed in float64
    (:func:`jdof_pipe.geometry.flow_from_depth_pose`).
    """
    T4 = np.eye(4)
    T4[:3] = np.asarray(T, np.float64)[:3]
    d = np.where(depth > 0, depth, far).astype(np.float64)
    with torch.no_grad():
        f = flow_from_depth_pose(torch.from_numpy(d)[None, None], torch.from_numpy(T4)[None],
                                 torch.from_numpy(np.asarray(K, np.float64))[None])
    return f[0].permute(1, 2, 0).numpy().astype(np.float32)


def independent_motion(flow: np.ndarray, depth: np.ndarray, T: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``|flow - static_flow(depth, T, K)|`` per pixel: ``(H, W, 2)`` flow -> ``(H, W)`` float32 px."""
    return np.linalg.norm(flow - static_flow(depth, T, K), axis=2)
