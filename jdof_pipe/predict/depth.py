"""Batched DepthNet inference on RGB frames of any size, at the network's working size."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from jdof_pipe.data.frames import to_working_size
from jdof_pipe.errors import UserError
from jdof_pipe.models import DepthNet, disp_to_depth
from jdof_pipe.speed import autocast_for, frames_in


def frames_to_tensor(images: Sequence[np.ndarray], size: tuple[int, int], device: torch.device) -> torch.Tensor:
    """``(H_i, W_i, 3)`` uint8 RGB frames -> ``(B, 3, h, w)`` float in [0, 1] at ``size = (w, h)``.

    Each frame is resized as the shard stage does (``to_working_size``: INTER_AREA, no crop).
    """
    batch = []
    for img in images:
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"expected (H, W, 3) uint8 RGB, got {img.shape} {img.dtype}")
        batch.append(to_working_size(img, (0, 0, img.shape[1], img.shape[0]), size))
    arr = np.ascontiguousarray(np.stack(batch).transpose(0, 3, 1, 2))
    return torch.from_numpy(arr).to(device).float().div_(255.0)


def check_size(size: tuple[int, int], levels: int, where: str) -> None:
    """A U-Net of ``levels`` levels needs ``w, h >= 2**levels``; a smaller size is a UserError."""
    need = 2 ** levels
    if min(size) < need:
        raise UserError(f"{where}: working size {size[0]}x{size[1]} is too small for this network "
                        f"(needs >= {need} px each way)")


class DepthPredictor:
    """``predictor(images) -> [(h, w) float32 disparity]``: the finest DepthNet output through
    ``disp_to_depth(disp, min_depth, max_depth)`` (the *scaled* disparity; depth = 1 / it), at the
    working ``size = (w, h)`` whatever the input frames' sizes. ``amp``: bf16 autocast and
    channels_last frames on CUDA (the net prepared with :func:`jdof_pipe.speed.prepare`)."""

    def __init__(self, net: DepthNet, min_depth: float, max_depth: float, size: tuple[int, int],
                 device: torch.device, amp: bool = False) -> None:
        check_size(size, len(net.unet.widths), "depth network")
        self.net, self.min_depth, self.max_depth = net, float(min_depth), float(max_depth)
        self.size, self.device = (int(size[0]), int(size[1])), device
        self.autocast, self.channels_last = autocast_for(device, amp), amp and device.type == "cuda"

    def __call__(self, images: Sequence[np.ndarray]) -> list[np.ndarray]:
        if not images:
            return []
        x = frames_in(frames_to_tensor(images, self.size, self.device), self.channels_last)
        with torch.inference_mode(), self.autocast():
            disp = self.net(x)[0].float()
            scaled, _ = disp_to_depth(disp, self.min_depth, self.max_depth)
        return list(scaled[:, 0].float().cpu().numpy())
