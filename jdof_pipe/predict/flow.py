"""Batched FlowNet inference on frame pairs of any size, and the DIS baseline with the same call."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from jdof_pipe.errors import UserError
from jdof_pipe.speed import autocast_for, frames_in
from jdof_pipe.flow.dis import DisFlow
from jdof_pipe.geometry.flow import resize_flow
from jdof_pipe.models import FlowNet
from jdof_pipe.predict.depth import check_size, frames_to_tensor

Pair = tuple[np.ndarray, np.ndarray]


class FlowPredictor:
    """``predictor([(frame_t, frame_t1), ...]) -> [(H, W, 2) float32]``: flow t -> t+1 in pixels
    of each pair's own resolution. The frames are resized to the working ``size = (w, h)``, the
    FlowNet's output at ``scale`` goes back to the pair's size with ``resize_flow`` (vectors scaled)."""

    def __init__(self, net: FlowNet, size: tuple[int, int], device: torch.device, scale: int = 0,
                 amp: bool = False) -> None:
        check_size(size, len(net.unet.widths), "flow network")
        if not 0 <= scale < net.num_scales:
            raise UserError(f"flow scale {scale} outside the network's {net.num_scales} scales")
        self.net, self.size, self.device, self.scale = net, (int(size[0]), int(size[1])), device, int(scale)
        self.autocast, self.channels_last = autocast_for(device, amp), amp and device.type == "cuda"

    def __call__(self, pairs: Sequence[Pair]) -> list[np.ndarray]:
        if not pairs:
            return []
        for a, b in pairs:
            if a.shape != b.shape:
                raise ValueError(f"a flow pair needs two frames of one size, got {a.shape} and {b.shape}")
        x = torch.cat((frames_to_tensor([a for a, _ in pairs], self.size, self.device),
                       frames_to_tensor([b for _, b in pairs], self.size, self.device)), dim=1)
        with torch.inference_mode(), self.autocast():
            flow = self.net(frames_in(x, self.channels_last))[self.scale].float()
        out = []
        for i, (a, _) in enumerate(pairs):
            full = resize_flow(flow[i:i + 1].float(), (a.shape[0], a.shape[1]))
            out.append(np.ascontiguousarray(full[0].permute(1, 2, 0).cpu().numpy()))
        return out


class DisPredictor:
    """The OpenCV DIS baseline as a predictor: full-resolution flow of each pair, no network."""

    def __init__(self, preset: str = "medium") -> None:
        self.dis = DisFlow(preset)

    def __call__(self, pairs: Sequence[Pair]) -> list[np.ndarray]:
        return [self.dis(a, b) for a, b in pairs]
