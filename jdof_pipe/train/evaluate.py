"""Quick depth check for training runs: AbsRel & co. of a DepthNet on a GT-depth split.

For the acceptance check and benchmarks, not the ``evaluate-depth`` stage: the split's frames
(KITTI raw layout, e.g. the synthetic world's ``splits/<split>/test_files.txt``) are resized to the
working size, the DepthNet's finest disparity goes through ``disp_to_depth`` and the benchmark
protocol (GT > 0, no crop, per-image median scaling, clamp to [1e-3, max_depth]) at the GT size.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn as nn

from jdof_pipe.data.frames import read_rgb
from jdof_pipe.data.kitti import image_path, parse_split_file, read_depth_png
from jdof_pipe.data.kitti_depth import annotated_depth_path
from jdof_pipe.errors import UserError
from jdof_pipe.metrics import benchmark_frame_errors, mean_errors
from jdof_pipe.models import disp_to_depth


@dataclass(frozen=True)
class EvalSample:
    """image ``(3, h, w)`` float in [0, 1] at the working size; gt ``(H, W)`` metres, 0 = none."""

    key: str
    image: torch.Tensor
    gt: np.ndarray


def load_eval_set(root: Path, split_file: Path, size: tuple[int, int]) -> list[EvalSample]:
    """Frames and GT depth of every split entry; ``size = (w, h)``. A missing GT is a UserError."""
    out = []
    for e in parse_split_file(split_file):
        key = f"{e.drive}_{e.frame:010d}_{e.side}"
        rgb = cv2.resize(read_rgb(image_path(root, e.folder, e.frame, e.side), key), size,
                         interpolation=cv2.INTER_AREA)
        gt_path = annotated_depth_path(root / e.date, e.folder, e.frame, e.side)  # <root>/<date>/<drive>/proj_depth
        if not gt_path.is_file():
            raise UserError(f"{gt_path}: no GT depth for sample {key}")
        image = torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1))).float() / 255.0
        out.append(EvalSample(key, image, read_depth_png(gt_path).astype(np.float64)))
    return out


@torch.no_grad()
def evaluate_depth(depth_net: nn.Module, samples: list[EvalSample], min_depth: float, max_depth: float,
                   batch_size: int = 8, device: str | torch.device = "cpu", eval_max: float = 80.0) -> dict[str, float]:
    """Mean per-frame depth errors (``abs_rel``, ``sq_rel``, ``rmse``, ...) over ``samples``."""
    was = depth_net.training
    depth_net.eval()
    per_frame = []
    try:
        for i in range(0, len(samples), batch_size):
            chunk = samples[i:i + batch_size]
            disp = depth_net(torch.stack([s.image for s in chunk]).to(device))[0]
            scaled, _ = disp_to_depth(disp, min_depth, max_depth)
            for s, d in zip(chunk, scaled[:, 0].float().cpu().numpy()):
                errors, _ = benchmark_frame_errors(s.gt, d, pred_is="disparity", max_depth=eval_max, sample=s.key)
                per_frame.append(errors)
    finally:
        depth_net.train(was)
    return mean_errors(per_frame)
