"""Per-sample optical-flow evaluation on the KITTI Flow 2015 layout: GT reading and Parquet rows."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import pyarrow as pa

from jdof_pipe.data.kitti import FlowSample, read_flow_png
from jdof_pipe.errors import UserError
from jdof_pipe.metrics import end_point_error, flow_errors

FLOW_ROW_SCHEMA = pa.schema(
    [("key", pa.string()), ("model", pa.string()), ("mask", pa.string())]
    + [(k, pa.float64()) for k in ("epe", "fl_all", "epe_sum", "fl_bg", "fl_fg")]
    + [(k, pa.int64()) for k in ("n_valid", "n_outliers", "n_valid_bg", "n_outliers_bg", "n_valid_fg",
                                  "n_outliers_fg")])


@dataclass(frozen=True)
class FlowGT:
    """One sample's GT: ``occ`` / ``noc`` as ``(flow (H, W, 2) float32, valid (H, W) bool)`` (noc
    None when the set has none) and ``obj_map`` ``(H, W)`` (> 0 = moving object) or None."""

    occ: tuple[np.ndarray, np.ndarray]
    noc: tuple[np.ndarray, np.ndarray] | None
    obj_map: np.ndarray | None


def read_obj_map(path: str) -> np.ndarray:
    """A KITTI ``obj_map`` PNG as ``(H, W)`` integers; unreadable is a UserError naming it."""
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None or img.ndim != 2:
        raise UserError(f"{path}: not a single-channel obj_map PNG")
    return img


def load_flow_gt(s: FlowSample) -> FlowGT:
    """GT flow (occ and, if present, noc) and obj_map of a sample that has GT flow."""
    if s.flow is None:
        raise UserError(f"sample {s.key}: no GT flow file")
    occ = read_flow_png(s.flow)
    noc = read_flow_png(s.flow_noc) if s.flow_noc is not None else None
    obj = read_obj_map(str(s.obj_map)) if s.obj_map is not None else None
    for name, arr in (("flow_noc", None if noc is None else noc[0]), ("obj_map", obj)):
        if arr is not None and arr.shape[:2] != occ[0].shape[:2]:
            raise UserError(f"sample {s.key}: {name} has size {arr.shape[:2]}, the GT flow {occ[0].shape[:2]}")
    return FlowGT(occ, noc, obj)


def sample_rows(key: str, model: str, pred: np.ndarray, gt: FlowGT) -> list[dict[str, Any]]:
    """One row per GT mask (occ, and noc when present) for prediction ``pred (H, W, 2)``."""
    if pred.shape != gt.occ[0].shape:
        raise UserError(f"sample {key}: predicted flow {pred.shape} vs GT {gt.occ[0].shape}")
    rows = []
    for mask, pair in (("occ", gt.occ), ("noc", gt.noc)):
        if pair is None:
            continue
        res = flow_errors(pred, pair[0], pair[1], gt.obj_map, sample=key)
        row: dict[str, Any] = {name: None for name in FLOW_ROW_SCHEMA.names}
        row.update({k: v for k, v in res.items() if k in row}, key=key, model=model, mask=mask)
        rows.append(row)
    return rows


def epe_map(pred: np.ndarray, flow: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``(H, W)`` float32 end-point error at valid pixels, NaN elsewhere."""
    out = end_point_error(pred, flow).astype(np.float32)
    out[~valid] = np.nan
    return out
