"""The three networks as the training step sees them: plain modules or their DDP wrappers."""

from __future__ import annotations

from dataclasses import dataclass

import torch.nn as nn

from jdof_pipe.models import JointNets


@dataclass
class TrainNets:
    """``depth``, ``pose``, ``flow``: what the step calls (each wrapped in DDP under torchrun, so
    each is called exactly once per step); ``raw``: the unwrapped :class:`JointNets` whose state is
    saved and whose parameters the optimisers hold."""

    depth: nn.Module
    pose: nn.Module
    flow: nn.Module
    raw: JointNets

    def train(self) -> None:
        self.raw.train()

    def eval(self) -> None:
        self.raw.eval()


def plain(nets: JointNets) -> TrainNets:
    """No wrapping (one process)."""
    return TrainNets(nets.depth, nets.pose, nets.flow, nets)
