"""``segment_motion``: a flow field -> motion regions (label 0 = primary/static, 1..k dynamic).

``mode="paper"`` follows the paper's "Optical flow-based motion segmentation": mean filters 3, 5, 9
(:mod:`.smooth`), Sobel of the smoothed flow thresholded at ``threshold`` px/px (:mod:`.edges`),
approximately enclosed outlines filled, 8-connected components, regions under the minimum area
dropped (:mod:`.regions`, :mod:`.fill`). Any flow discontinuity outlines a region, so besides
moving objects it also separates static objects at a different depth from their background
(poles, trees, parked cars' tops), the sky, and near-road patches where the ego-motion flow itself
changes faster than the threshold.

``mode="residual"`` first removes the dominant (ego-)motion (:mod:`.residual`): what no static
scene point could do under the fitted camera motion is segmented; see there for what it can and
cannot see.

``mode="hybrid"`` is the union (:mod:`.hybrid`): the paper's regions plus the residual mode's
moving regions where the paper saw nothing.

``mode="contact"`` keeps the paper's regions only where the flow, read as a static point under
the fitted ego-motion, stands off the ground (:mod:`.contact`): a car floating above the road
(oncoming) or a point beyond it (a car ahead at our speed; with ``flow_back=`` only where the flow
t -> t-1 agrees). The paper's regions it does not confirm join the static region 0 or, with
``unconfirmed="ignore"``, get :data:`~jdof_pipe.segmentation.regions.IGNORE`: an outlined flow
discontinuity that does not read as motion is where the flow is least trusted (a static object
leaving the view, a depth edge), so training leaves it out rather than fit the flow there.

``mode="rigid"`` compares the flow with a given rigid flow (``rigid=``: the flow the current depth
and pose give a static scene, :mod:`.rigid`): what disagrees by more than ``rigid_px`` and
``rigid_ratio`` times the rigid flow is moving.

Sizes: the minimum area is given in px at the paper's 352 x 1216 and scaled by the image area;
the mean-filter kernels, the bridged outline gap, the labelling block and ``rigid_px`` are given in
px at the paper's width 1216 and scaled by ``W / 1216`` (:mod:`.scale`: at 416 px the kernels are 1, 1, 3
and labelling is per pixel), so the edge threshold in px/px means the same at every size.
"""

from __future__ import annotations

import cv2
import numpy as np

from jdof_pipe.errors import UserError
from jdof_pipe.segmentation.edges import core_mask
from jdof_pipe.segmentation.regions import IGNORE, label_regions
from jdof_pipe.segmentation.residual import RATIO as RESIDUAL_RATIO
from jdof_pipe.segmentation.residual import THRESHOLD as RESIDUAL_THRESHOLD
from jdof_pipe.segmentation.residual import segment_residual
from jdof_pipe.segmentation.rigid import PX as RIGID_PX
from jdof_pipe.segmentation.rigid import RATIO as RIGID_RATIO
from jdof_pipe.segmentation.rigid import segment_rigid
from jdof_pipe.segmentation.scale import scale_block, scale_kernels, width_scale
from jdof_pipe.segmentation.smooth import PAPER_KERNELS, smooth_flow
from jdof_pipe.segmentation.workspace import workspace

REFERENCE_SHAPE = (352, 1216)
PAPER_MIN_AREA = 3000
MODES = ("paper", "residual", "hybrid", "rigid", "contact")
UNCONFIRMED = ("static", "ignore")


def effective_min_area(shape: tuple[int, ...], min_area: float | None = None) -> float:
    """``min_area`` (px at 352 x 1216; None = the paper's 3000) scaled to an ``(H, W, ...)`` image."""
    a = PAPER_MIN_AREA if min_area is None else float(min_area)
    return a * shape[0] * shape[1] / (REFERENCE_SHAPE[0] * REFERENCE_SHAPE[1])


def _check(flow: np.ndarray, mode: str, min_area: float | None, threshold: float) -> np.ndarray:
    ok = isinstance(flow, np.ndarray) and flow.ndim == 3 and flow.shape[2] == 2
    if not ok or min(flow.shape[:2]) < 4:
        raise UserError(f"segment_motion: flow must be an (H, W, 2) array with H, W >= 4, got "
                        f"{getattr(flow, 'shape', type(flow).__name__)}")
    if mode not in MODES:
        raise UserError(f"segment_motion: mode must be one of {MODES}, got {mode!r}")
    if not threshold > 0:
        raise UserError(f"segment_motion: threshold must be > 0 px/px, got {threshold}")
    if min_area is not None and not min_area >= 0:
        raise UserError(f"segment_motion: min_area must be >= 0 px, got {min_area}")
    return _finite(flow, "flow")


def _finite(flow: np.ndarray, name: str) -> np.ndarray:
    flow = np.ascontiguousarray(flow, dtype=np.float32)
    if not np.isfinite(cv2.sumElems(flow)[:2]).all():  # one SIMD pass; NaN or inf anywhere shows
        raise UserError(f"segment_motion: {name} has NaN or infinite values")
    return flow


def _like_flow(a: np.ndarray, shape: tuple[int, ...], name: str, what: str) -> np.ndarray:
    """A second ``(H, W, 2)`` field (``name`` the argument, ``what`` it in words): the flow's shape, finite."""
    if not isinstance(a, np.ndarray) or a.shape != shape:
        raise UserError(f"segment_motion: {name} must be an array of the flow's shape {shape}, got "
                        f"{getattr(a, 'shape', type(a).__name__)}")
    return _finite(a, what)


def _check_rigid(rigid: np.ndarray | None, shape: tuple[int, ...], px: float, ratio: float) -> np.ndarray:
    if rigid is None:
        raise UserError("segment_motion: mode 'rigid' needs the rigid flow of the depth and pose (rigid=, (H, W, 2))")
    if not (px >= 0 and ratio >= 0):
        raise UserError(f"segment_motion: rigid_px and rigid_ratio must be >= 0, got {px} and {ratio}")
    return _like_flow(rigid, shape, "rigid", "rigid flow")


def _contact(paper: np.ndarray, flow: np.ndarray, smoothed: np.ndarray, K: np.ndarray | None, area: float,
             kernels: tuple[int, ...], flow_back: np.ndarray | None, unconfirmed: str) -> np.ndarray:
    """Contact mode on the paper's labels ``(H, W)`` uint8 (:func:`segment_motion`'s arguments)."""
    from jdof_pipe.segmentation.contact import contact_filter
    from jdof_pipe.segmentation.egomotion import fit_egomotion, guess_intrinsics

    Kc = guess_intrinsics(*flow.shape[:2]) if K is None else np.asarray(K, np.float64)
    ego = fit_egomotion(smoothed, Kc)
    back = None
    if flow_back is not None:
        flow_back = _like_flow(flow_back, flow.shape, "flow_back", "flow t -> t-1")
        back = (flow_back, fit_egomotion(smooth_flow(flow_back, kernels), Kc))
    out = contact_filter(paper, flow, ego, area, back=back)
    if unconfirmed == "ignore":
        out[(paper > 0) & (out == 0)] = IGNORE
    return out


def segment_motion(flow: np.ndarray, mode: str = "paper", min_area: float | None = None,
                   threshold: float = 0.5, *, kernels: tuple[int, ...] = PAPER_KERNELS,
                   bridge: float = 8.0, block: int = 2, K: np.ndarray | None = None,
                   residual_threshold: float = RESIDUAL_THRESHOLD, residual_ratio: float = RESIDUAL_RATIO,
                   rigid: np.ndarray | None = None, rigid_px: float = RIGID_PX, rigid_ratio: float = RIGID_RATIO,
                   flow_back: np.ndarray | None = None, rigid_back: np.ndarray | None = None,
                   scale: float | None = None, unconfirmed: str = "static") -> np.ndarray:
    """Segment a flow field into motion regions.

    flow: ``(H, W, 2)`` float32, (u, v) in px. Returns ``(H, W)`` uint8 labels 0..k (k <= 254),
    1..k by decreasing area. Label 0 is the primary (static) region: in ``paper`` mode the largest
    region, in ``residual`` mode every pixel the fitted ego-motion explains (connected or not), in
    ``hybrid`` mode the paper's, less the residual moving regions added, in ``rigid`` mode every
    pixel the rigid flow explains, in ``contact`` mode every pixel outside the kept parts (with
    ``unconfirmed="ignore"`` only those outside the paper's dynamic regions). Every pixel has a label: outline pixels join their nearest region, regions under the minimum
    area merge into the neighbour they share the longest border with.

    mode: ``"paper"``, ``"residual"``, ``"hybrid"``, ``"rigid"`` or ``"contact"`` (module docstring). min_area: px
    at 352 x 1216, None = 3000, scaled by ``H * W / (352 * 1216)``. threshold: flow-gradient threshold in px/px
    (3x3 Sobel / 8) in ``paper`` mode. kernels: the mean-filter sizes, bridge: outline gaps up to
    about this many px are closed, block: the labelling grid (2 = 2x2 blocks; 1 = per pixel), all
    three in px of a 1216 px wide image, scaled by ``scale`` (None = ``W / 1216``; 1 = use them
    as given). K: ``(3, 3)``
    intrinsics at this resolution for ``residual``, ``hybrid`` and ``contact`` mode (None: a KITTI-like guess from the size).
    residual_threshold, residual_ratio: ``residual`` mode calls a pixel moving when the flow no
    static point explains exceeds this many px and this fraction of the rotation-free flow.
    rigid: ``(H, W, 2)`` float32 rigid flow t -> t+1 (px) for ``rigid`` mode; rigid_px (px of a 1216
    px wide image, scaled like ``bridge``), rigid_ratio: ``rigid`` mode calls a pixel moving when
    ``|flow - rigid| > max(rigid_px, rigid_ratio * |rigid|)``. flow_back, rigid_back: ``(H, W, 2)``
    flow and rigid flow t -> t-1 (both or neither; ``rigid`` mode): a pixel whose rigid flow or flow
    t -> t+1 leaves the image is tested against them instead (:mod:`.rigid`). In ``contact`` mode flow_back
    alone: a point beyond the ground must be one in t-1 too (:mod:`.contact`). unconfirmed
    (``contact`` mode): ``"static"`` (the paper's regions the contact test drops join region 0) or
    ``"ignore"`` (they get label :data:`~jdof_pipe.segmentation.regions.IGNORE`, 255: in no region).
    """
    flow = _check(flow, mode, min_area, threshold)
    if unconfirmed not in UNCONFIRMED or (unconfirmed != "static" and mode != "contact"):
        raise UserError(f"segment_motion: unconfirmed must be one of {UNCONFIRMED}, and other than 'static' "
                        f"only in mode 'contact'; got {unconfirmed!r} in mode {mode!r}")
    area = effective_min_area(flow.shape, min_area)
    s = width_scale(flow.shape[1]) if scale is None else float(scale)
    kernels, bridge, block = scale_kernels(tuple(kernels), s), bridge * s, scale_block(block, s)
    if mode == "rigid":
        rigid = _check_rigid(rigid, flow.shape, rigid_px, rigid_ratio)
        if (flow_back is None) != (rigid_back is None):
            raise UserError("segment_motion: flow_back and rigid_back go together (the flows t -> t-1)")
        if flow_back is not None:
            flow_back = _like_flow(flow_back, flow.shape, "flow_back", "flow t -> t-1")
            rigid_back = _like_flow(rigid_back, flow.shape, "rigid_back", "rigid flow t -> t-1")
        return segment_rigid(flow, rigid, area, px=rigid_px * s, ratio=rigid_ratio, bridge=bridge, block=block,
                             back=flow_back, rigid_back=rigid_back)
    if rigid_back is not None or (flow_back is not None and mode != "contact"):
        raise UserError(f"segment_motion: flow_back and rigid_back are for mode 'rigid' (both), flow_back "
                        f"alone for mode 'contact'; mode is {mode!r}")
    if mode in ("residual", "hybrid"):
        moving = segment_residual(flow, area, K=K, kernels=kernels, threshold=residual_threshold,
                                  ratio=residual_ratio, bridge=bridge, block=block)
        if mode == "residual":
            return moving
    ws = workspace(*flow.shape[:2])
    core = core_mask(smooth_flow(flow, kernels, out=ws.smoothed), threshold, ws)
    labels = label_regions(core, area, bridge=bridge, block=block)
    if mode == "contact":
        return _contact(labels, flow, ws.smoothed, K, area, kernels, flow_back, unconfirmed)
    if mode == "hybrid":
        from jdof_pipe.segmentation.hybrid import combine

        return combine(labels, moving, area)
    return labels
