"""``segment_motion(mode="rigid")``: flag pixels where the flow disagrees with the rigid flow.

The rigid flow is where each pixel would go if the scene were static: the flow
:func:`jdof_pipe.geometry.flow_from_depth_pose` gives for the current depth and camera pose (the
``flow`` stage's ``rigid`` arrays, :mod:`jdof_pipe.flow.rigid`, from a train checkpoint's DepthNet
and PoseNet). Unlike ``residual`` mode it knows each pixel's depth, so it also sees motion along
the epipolar lines (oncoming cars, cars slower than the camera), which flow alone cannot tell
from a static point at another depth; and unlike ``paper`` mode a static depth edge (a pole, a
parked car) leaves nothing. It is only as good as the depth and pose: where the DepthNet is wrong,
static pixels disagree too.

A pixel (on the labelling grid: block means of both flows, :func:`.moving.grid_mean`) is moving when

    ``|flow - rigid| > max(px, ratio * |rigid|)``

``px`` (in px of this image) absorbs the flow's own noise; ``ratio`` lets the tolerance grow with
the displacement, where flow, depth and pose errors all grow (near road, image borders): a static
pixel whose flow is 20 % off a large rigid flow stays static at ratio 0.3. The decisions become
regions as in residual mode (:mod:`.moving`: majority vote, closing, 8-connected components,
small regions dropped, static components -> 0, moving ones 1..k by area).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Iterable

import numpy as np

from jdof_pipe.segmentation.moving import grid_mean, moving_labels

PX = 4.4      # px at the paper's 1216 px width (segment_motion scales it): 1.5 px at 416
RATIO = 0.3   # of the rigid flow's magnitude

if TYPE_CHECKING:
    from jdof_pipe.cache.entry import Entry


def disagrees(flow: np.ndarray, rigid: np.ndarray, px: float, ratio: float) -> np.ndarray:
    """``(H, W)`` bool: ``|flow - rigid| > max(px, ratio * |rigid|)``, flow and rigid ``(H, W, 2)`` float32 px."""
    d = flow - rigid
    err = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])
    mag = np.sqrt(rigid[..., 0] * rigid[..., 0] + rigid[..., 1] * rigid[..., 1])
    return err > np.maximum(np.float32(px), np.float32(ratio) * mag)


def segment_rigid(flow: np.ndarray, rigid: np.ndarray, min_area: float, px: float = PX, ratio: float = RATIO,
                  bridge: float = 8.0, block: int = 2) -> np.ndarray:
    """Rigid-mode labels for ``flow`` and ``rigid`` ``(H, W, 2)`` float32 -> ``(H, W)`` uint8, 0 = static,
    1..k moving regions by area (module docstring).

    min_area, px, bridge and block in px of this image (``segment_motion`` passes them already scaled).
    """
    h, w = flow.shape[:2]
    moving = disagrees(grid_mean(flow, block), grid_mean(rigid, block), px, ratio)
    return moving_labels(moving, min_area, bridge, block, (h, w))


def load_rigid_flows(flow_entry: "Entry", part: str, keys: Iterable[str]) -> dict[str, np.ndarray]:
    """``{key: (H, W, 2) float16}``: a flow entry's rigid flows of one part (``rigid/<part>.npz``,
    written by the flow stage with ``rigid: true``), one for each of ``keys``; a UserError when the
    entry has none or lacks a key."""
    from jdof_pipe.errors import UserError
    from jdof_pipe.flow.layout import flow_file
    from jdof_pipe.npzio import load_npz

    path = flow_entry.file(flow_file(part, rigid=True))
    if not path.is_file():
        raise UserError(f"{flow_entry.path}: segment mode rigid needs the flow entry's rigid flows (rigid/{part}.npz): "
                        "build it with flow params source: checkpoint, rigid: true and a kind: train checkpoint")
    rigids = load_npz(path)
    missing = sorted(set(keys) - set(rigids))
    if missing:
        raise UserError(f"{path}: no rigid flow for sample {missing[0]!r}")
    return rigids
