"""Files ``jdof-pipe predict`` writes per frame, under ``<out>/<sequence>/``:

* ``<stem>_depth.png``   KITTI depth encoding (uint16, value = depth * 256; up to 255.99)
* ``<stem>_depth.npy``   float32 ``(H, W)`` depth at the input's resolution
* ``<stem>_flow.png``    KITTI flow PNG of the flow to the next frame of the sequence (not the last)
* ``<stem>_preview.png`` frame | depth (colour map) [| flow (colour wheel)]

Depth is ``1 / disparity`` after monodepth2's ``disp_to_depth`` with the checkpoint's depth range,
the disparity resized (bilinear) to the input size first. A self-supervised monocular network
knows depth only up to a scale: the values are relative, not metres.
"""

from __future__ import annotations

import io
from pathlib import Path

import cv2
import numpy as np

from jdof_pipe.atomic import write_bytes
from jdof_pipe.data.kitti_png import write_depth_png, write_flow_png
from jdof_pipe.metrics.protocols import prediction_at_gt_size
from jdof_pipe.viz.depth_color import depth_to_rgb
from jdof_pipe.viz.flow_color import flow_to_rgb
from jdof_pipe.viz.overlay import side_by_side


def depth_at(disp: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Scaled disparity ``(h, w)`` -> depth ``(H, W)`` float32 at ``shape = (H, W)``."""
    return prediction_at_gt_size(disp, shape, "disparity").astype(np.float32)


def write_depth(folder: Path, stem: str, depth: np.ndarray) -> None:
    write_depth_png(folder / f"{stem}_depth.png", depth)
    buf = io.BytesIO()
    np.save(buf, depth.astype(np.float32), allow_pickle=False)
    write_bytes(folder / f"{stem}_depth.npy", buf.getvalue())


def write_flow(folder: Path, stem: str, flow: np.ndarray) -> None:
    write_flow_png(folder / f"{stem}_flow.png", flow)


def write_preview(folder: Path, stem: str, rgb: np.ndarray, depth: np.ndarray, flow: np.ndarray | None) -> None:
    panels = [rgb, depth_to_rgb(depth)] + ([flow_to_rgb(flow)] if flow is not None else [])
    ok, buf = cv2.imencode(".png", cv2.cvtColor(side_by_side(panels), cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"cannot encode the preview of {stem}")
    write_bytes(folder / f"{stem}_preview.png", buf.tobytes())
