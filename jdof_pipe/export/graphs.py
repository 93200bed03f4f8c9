"""The exported graphs: what goes in and out, normalisation included, so a consumer needs no code
of ours. Both take RGB frames as float32 ``(B, 3, H, W)`` in [0, 1] at the working size ``(w, h)``
recorded in ``model.json`` (``B`` is dynamic):

* ``depthnet``: ``image -> disparity (B, 1, H, W)``, the scaled disparity of ``disp_to_depth``
  (depth = 1 / disparity, in the network's ``[min_depth, max_depth]``; monocular: up to scale);
* ``flownet``: ``(frame_t, frame_t1) -> flow (B, 2, H, W)``, t -> t+1 in pixels of the working
  size (channel 0 = u), the finest output.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from jdof_pipe.models import DepthNet, FlowNet, disp_to_depth


class DepthGraph(nn.Module):
    def __init__(self, net: DepthNet, min_depth: float, max_depth: float) -> None:
        super().__init__()
        self.net, self.min_depth, self.max_depth = net, float(min_depth), float(max_depth)

    def forward(self, image: Tensor) -> Tensor:
        return disp_to_depth(self.net(image)[0], self.min_depth, self.max_depth)[0]


class FlowGraph(nn.Module):
    def __init__(self, net: FlowNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, frame_t: Tensor, frame_t1: Tensor) -> Tensor:
        return self.net(torch.cat((frame_t, frame_t1), dim=1))[0]
