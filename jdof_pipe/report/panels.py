"""The pictures of one report sample row, as ``(caption, RGB)`` panels.

Depth rows: frame | predicted depth | GT depth | AbsRel error | moving objects (where masks exist).
Flow rows: frame | predicted flow | GT flow | motion regions of the predicted flow | EPE | obj_map.
Mask rows (training): frame | first masks | latest refreshed masks.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from jdof_pipe.segmentation import segment_motion
from jdof_pipe.segmentation.regions import dynamic_count
from jdof_pipe.viz.depth_color import INVALID, depth_to_rgb, dilate_sparse, error_to_rgb
from jdof_pipe.viz.flow_color import flow_to_rgb
from jdof_pipe.viz.overlay import overlay_labels

Panel = tuple[str, np.ndarray]
ABS_REL_MAX = 0.5  # error colour scale: AbsRel 0 (dark) .. 0.5 and above (bright)
EPE_MAX = 10.0  # px


def _sparse(valid: np.ndarray) -> bool:
    return float(valid.mean()) < 0.3


def depth_panels(s: Mapping[str, np.ndarray]) -> list[Panel]:
    """Panels of an ``evaluate-depth`` sample (``image, gt, pred, error, valid[, dynamic]``)."""
    gt_valid = s["gt"] > 0
    gt_rgb = depth_to_rgb(s["gt"])
    if _sparse(gt_valid):
        gt_rgb = dilate_sparse(gt_rgb, gt_valid)
    err = error_to_rgb(s["error"], ABS_REL_MAX)
    if _sparse(s["valid"]):
        err = dilate_sparse(err, s["valid"])
    panels = [("frame", s["image"]), ("predicted depth", depth_to_rgb(s["pred"])), ("GT depth", gt_rgb),
              (f"AbsRel error (0 - {ABS_REL_MAX})", err)]
    if "dynamic" in s:
        panels.append(("moving objects (GT)", overlay_labels(s["image"], s["dynamic"].astype(np.uint8))))
    return panels


def flow_panels(s: Mapping[str, np.ndarray], min_area: float | None = None) -> list[Panel]:
    """Panels of an ``evaluate-flow`` sample (``image, pred, gt, valid, epe[, obj_map]``)."""
    valid = s["valid"]
    mag = np.hypot(s["gt"][..., 0], s["gt"][..., 1])
    max_flow = float(mag[valid].max()) if valid.any() else None
    gt_rgb = flow_to_rgb(np.where(valid[..., None], s["gt"], 0.0), max_flow)
    gt_rgb[~valid] = INVALID
    labels = segment_motion(s["pred"].astype(np.float32), mode="paper", min_area=min_area)
    panels = [("frame t", s["image"]), ("predicted flow", flow_to_rgb(s["pred"], max_flow)), ("GT flow", gt_rgb),
              (f"motion regions of the prediction ({int(labels.max())} dynamic)", overlay_labels(s["image"], labels)),
              (f"end-point error (0 - {EPE_MAX:g} px)", error_to_rgb(s["epe"], EPE_MAX))]
    if "obj_map" in s:
        panels.append(("obj_map (moving objects)", overlay_labels(s["image"], (s["obj_map"] > 0).astype(np.uint8))))
    return panels


def flow_key(size: int = 64) -> np.ndarray:
    """The flow colour wheel: ``(size, size, 3)`` RGB of a flow pointing away from the centre."""
    c = (size - 1) / 2.0
    v, u = np.mgrid[0:size, 0:size].astype(np.float32) - c
    inside = np.hypot(u, v) <= c
    rgb = flow_to_rgb(np.stack((u, v), axis=-1) * inside[..., None], max_flow=c)
    rgb[~inside] = 255
    return rgb


def mask_panels(frame: np.ndarray, first: np.ndarray, latest: np.ndarray | None) -> list[Panel]:
    """A training sample's frame with its first and (if any) latest refreshed region labels."""
    panels = [("frame t", frame), (f"first masks ({dynamic_count(first)} dynamic)", overlay_labels(frame, first))]
    if latest is not None:
        panels.append((f"latest refreshed masks ({dynamic_count(latest)} dynamic)", overlay_labels(frame, latest)))
    return panels
