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

The minimum area is given in px at the paper's 352 x 1216 and scaled by the image area.
"""

from __future__ import annotations

import cv2
import numpy as np

from jdof_pipe.errors import UserError
from jdof_pipe.segmentation.edges import core_mask
from jdof_pipe.segmentation.regions import label_regions
from jdof_pipe.segmentation.smooth import PAPER_KERNELS, smooth_flow
from jdof_pipe.segmentation.workspace import workspace

REFERENCE_SHAPE = (352, 1216)
PAPER_MIN_AREA = 3000
MODES = ("paper", "residual")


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
    flow = np.ascontiguousarray(flow, dtype=np.float32)
    if not np.isfinite(cv2.sumElems(flow)[:2]).all():  # one SIMD pass; NaN or inf anywhere shows
        raise UserError("segment_motion: flow has NaN or infinite values")
    return flow


def segment_motion(flow: np.ndarray, mode: str = "paper", min_area: float | None = None,
                   threshold: float = 0.5, *, kernels: tuple[int, ...] = PAPER_KERNELS,
                   bridge: float = 8.0, block: int = 2, K: np.ndarray | None = None,
                   residual_threshold: float = 1.0, residual_ratio: float = 0.4) -> np.ndarray:
    """Segment a flow field into motion regions.

    flow: ``(H, W, 2)`` float32, (u, v) in px. Returns ``(H, W)`` uint8 labels 0..k (k <= 254),
    1..k by decreasing area. Label 0 is the primary (static) region: in ``paper`` mode the largest
    region, in ``residual`` mode every pixel the fitted ego-motion explains (connected or not).
    Every pixel has a label: outline pixels join their nearest region, regions under the minimum
    area merge into the neighbour they share the longest border with.

    mode: ``"paper"`` or ``"residual"`` (module docstring). min_area: px at 352 x 1216, None = 3000,
    scaled by ``H * W / (352 * 1216)``. threshold: flow-gradient threshold in px/px (3x3 Sobel / 8)
    in ``paper`` mode. kernels: the mean-filter sizes. bridge: outline gaps up to about this many px
    are closed. block: the labelling grid (2 = 2x2 blocks; 1 = per pixel, slower). K: ``(3, 3)``
    intrinsics at this resolution for ``residual`` mode (None: a KITTI-like guess from the size).
    residual_threshold, residual_ratio: ``residual`` mode calls a pixel moving when the flow no
    static point explains exceeds this many px and this fraction of the rotation-free flow.
    """
    flow = _check(flow, mode, min_area, threshold)
    area = effective_min_area(flow.shape, min_area)
    if mode == "residual":
        from jdof_pipe.segmentation.residual import segment_residual

        return segment_residual(flow, area, K=K, kernels=kernels, threshold=residual_threshold,
                                ratio=residual_ratio, bridge=bridge, block=block)
    ws = workspace(*flow.shape[:2])
    core = core_mask(smooth_flow(flow, kernels, out=ws.smoothed), threshold, ws)
    return label_regions(core, area, bridge=bridge, block=block)
