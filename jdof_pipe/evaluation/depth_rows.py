"""Per-frame depth evaluation rows: one frame's errors (all / static / dynamic) under a protocol.

The protocol steps are :mod:`jdof_pipe.metrics.protocols` (resize the disparity to the GT size,
invert, valid pixels, per-image median scaling, clamp); this module picks the options and lays
the result out as a flat Parquet row (:data:`DEPTH_ROW_SCHEMA`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa

from jdof_pipe.errors import UserError
from jdof_pipe.metrics import DEPTH_KEYS, PreparedFrame, prepare_frame, split_static_dynamic


@dataclass(frozen=True)
class DepthProtocol:
    """``eigen``: ``min_depth < gt < max_depth`` (+ Garg crop); ``benchmark``: ``gt > 0``, no crop by
    default. Both: per-image median scaling (unless off) and a clamp to ``[min_depth, max_depth]``."""

    name: str
    min_depth: float = 1e-3
    max_depth: float = 80.0
    garg_crop: bool = True
    median_scaling: bool = True

    @property
    def bound_gt(self) -> bool:
        return self.name == "eigen"

    def options(self) -> dict[str, Any]:
        """Keyword arguments of the :mod:`jdof_pipe.metrics.protocols` functions."""
        return {"pred_is": "disparity", "min_depth": self.min_depth, "max_depth": self.max_depth,
                "garg_crop": self.garg_crop, "bound_gt": self.bound_gt, "median_scaling": self.median_scaling}


def depth_protocol(gt_protocol: str, protocol: str = "auto", garg_crop: bool | None = None,
                   min_depth: float = 1e-3, max_depth: float = 80.0, median_scaling: bool = True) -> DepthProtocol:
    """The evaluation protocol for GT exported with ``gt_protocol``: ``auto`` is eigen for velodyne GT
    and benchmark for annotated / depth-selection GT; ``garg_crop`` None = on for eigen only."""
    name = protocol if protocol != "auto" else ("eigen" if gt_protocol == "eigen" else "benchmark")
    if name not in ("eigen", "benchmark"):
        raise UserError(f"evaluate-depth: protocol must be auto, eigen or benchmark, got {protocol!r}")
    if not 0 <= min_depth < max_depth:
        raise UserError(f"evaluate-depth: need 0 <= min_depth < max_depth, got {min_depth}, {max_depth}")
    crop = (name == "eigen") if garg_crop is None else bool(garg_crop)
    return DepthProtocol(name, float(min_depth), float(max_depth), crop, bool(median_scaling))


def _metric_fields(prefix: str) -> list[tuple[str, pa.DataType]]:
    return [(f"{prefix}{k}", pa.float64()) for k in DEPTH_KEYS]


DEPTH_ROW_SCHEMA = pa.schema(
    [("key", pa.string()), ("model", pa.string()), ("ratio", pa.float64()), ("n_valid", pa.int64()),
     ("n_static", pa.int64()), ("n_dynamic", pa.int64()), ("has_mask", pa.bool_())]
    + _metric_fields("") + _metric_fields("static_") + _metric_fields("dynamic_"))


def frame_row(key: str, model: str, gt: np.ndarray, disp: np.ndarray, dynamic: np.ndarray | None,
              protocol: DepthProtocol) -> dict[str, Any]:
    """One row: gt ``(H, W)`` metres (0 = none), disp ``(h, w)`` scaled disparity, dynamic ``(H, W)``
    bool or None. Static / dynamic metrics are None without a mask or without such valid pixels."""
    mask = dynamic if dynamic is not None else np.zeros(gt.shape, dtype=bool)
    res: dict[str, Any] = split_static_dynamic(gt, disp, mask, sample=key, **protocol.options())
    n_static, n_dynamic = int(res["n_static"]), int(res["n_dynamic"])
    row: dict[str, Any] = {"key": key, "model": model, "ratio": float(res["ratio"]),
                           "n_valid": n_static + n_dynamic, "n_static": n_static if dynamic is not None else 0,
                           "n_dynamic": n_dynamic, "has_mask": dynamic is not None}
    for part, prefix in (("all", ""), ("static", "static_"), ("dynamic", "dynamic_")):
        errs = res[part] if (part == "all" or dynamic is not None) else None
        for k in DEPTH_KEYS:
            row[f"{prefix}{k}"] = None if errs is None else float(errs[k])
    return row


def prepared(gt: np.ndarray, disp: np.ndarray, protocol: DepthProtocol, key: str) -> PreparedFrame:
    """The frame after resize, median scaling and clamp (for pictures of the errors)."""
    return prepare_frame(gt, disp, sample=key, **protocol.options())


def abs_rel_map(frame: PreparedFrame) -> np.ndarray:
    """``(H, W)`` float32 ``|gt - pred| / gt`` at valid pixels, NaN elsewhere."""
    out = np.full(frame.gt.shape, np.nan, dtype=np.float32)
    v = frame.valid
    out[v] = (np.abs(frame.gt[v] - frame.pred[v]) / frame.gt[v]).astype(np.float32)
    return out
