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

With the flows t -> t-1 as well (the ``flow`` stage's ``backward: true``), a pixel whose rigid flow
t -> t+1 or whose flow t -> t+1 leaves the image is tested against t-1 instead: it has no match in
frame t+1, so the flow's error there is no evidence of motion (the near road along the lower border
of a forward drive, where DIS makes many of its static false positives), while it is still seen in
t-1. Either flow may be the one that knows: the rigid flow of a depth predicted too far stays in
view where the point leaves it, and a flow that under-reads a large displacement stays in view
where the rigid flow leaves it. Pixels that both keep in view are tested forward only, as without
the backward flows.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Iterable

import numpy as np

from jdof_pipe.flow.validity import in_view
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
                  bridge: float = 8.0, block: int = 2, back: np.ndarray | None = None,
                  rigid_back: np.ndarray | None = None) -> np.ndarray:
    """Rigid-mode labels for ``flow`` and ``rigid`` ``(H, W, 2)`` float32 -> ``(H, W)`` uint8, 0 = static,
    1..k moving regions by area (module docstring). ``back``, ``rigid_back``: the flow and the rigid
    flow t -> t-1 (both or neither), the test where the rigid flow or the flow t -> t+1 leaves the image.

    min_area, px, bridge and block in px of this image (``segment_motion`` passes them already scaled).
    """
    h, w = flow.shape[:2]
    rigid_grid, flow_grid = grid_mean(rigid, block), grid_mean(flow, block)
    moving = disagrees(flow_grid, rigid_grid, px, ratio)
    if back is not None and rigid_back is not None:
        behind = disagrees(grid_mean(back, block), grid_mean(rigid_back, block), px, ratio)
        ahead = in_view(rigid_grid, block, (h, w)) & in_view(flow_grid, block, (h, w))
        moving = np.where(ahead, moving, behind)
    return moving_labels(moving, min_area, bridge, block, (h, w))


def load_rigid_flows(flow_entry: "Entry", part: str,
                     keys: Iterable[str]) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, np.ndarray]]:
    """What rigid mode reads of one part of a flow entry, each ``{key: (H, W, 2) float16}`` for every
    one of ``keys``: ``(rigid, back, rigid_back)``, the rigid flow t -> t+1 (``rigid/``, flow params
    ``rigid: true``) and, where the entry has them (``backward: true``), the flow and the rigid flow
    t -> t-1 (``back/``, ``rigid_back/``; ``{}`` otherwise). A UserError when a file or a key is missing."""
    from jdof_pipe.flow.layout import has_backward

    keys = list(keys)
    rigid = _load(flow_entry, part, keys, rigid=True, backward=False)
    if not has_backward(flow_entry):
        return rigid, {}, {}
    return rigid, _load(flow_entry, part, keys, rigid=False, backward=True), _load(flow_entry, part, keys,
                                                                                   rigid=True, backward=True)


def load_back_flows(flow_entry: "Entry", part: str, keys: Iterable[str]) -> dict[str, np.ndarray]:
    """What contact mode reads besides the flow: ``{key: (H, W, 2) float16}``, the flows t -> t-1 of
    ``keys`` where the entry has them (flow params ``backward: true``), else ``{}``."""
    from jdof_pipe.flow.layout import has_backward

    return _load(flow_entry, part, list(keys), rigid=False, backward=True) if has_backward(flow_entry) else {}


def _load(flow_entry: "Entry", part: str, keys: list[str], rigid: bool, backward: bool) -> dict[str, np.ndarray]:
    from jdof_pipe.errors import UserError
    from jdof_pipe.flow.layout import flow_file, load_flows

    name = flow_file(part, rigid=rigid, backward=backward)
    if not flow_entry.file(name).is_file():
        what = ("rigid flows" if rigid else "flows") + (" t -> t-1" if backward else "")
        how = "backward: true" if not rigid else "rigid: true (backward: true for t -> t-1) and a kind: train checkpoint"
        raise UserError(f"{flow_entry.path}: segment mode {'rigid' if rigid else 'rigid or contact'} needs the flow "
                        f"entry's {what} ({name}): build it with flow params {how}")
    arrays = load_flows(flow_entry, part, rigid=rigid, backward=backward)
    missing = sorted(set(keys) - set(arrays))
    if missing:
        raise UserError(f"{flow_entry.file(name)}: no {'rigid ' if rigid else ''}flow for sample {missing[0]!r}")
    return arrays
