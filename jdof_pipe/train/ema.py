"""An exponential moving average of the three nets' weights (``train`` param ``ema_decay``).

After every optimiser step ``avg <- decay * avg + (1 - decay) * w`` for every parameter; buffers
(none in these nets today) are copied. The average is what the run hands on: ``checkpoint.pt``'s
``models`` and ``flownet.pt`` hold it (the raw weights stay in the checkpoint as ``raw_models``),
and a mask refresh segments the averaged FlowNet's flow. At a small budget with lr 1e-3 the raw
weights swing from step to step; the average of the last ~1 / (1 - decay) steps does not.
"""

from __future__ import annotations

import copy
from typing import Any

import torch

from jdof_pipe.models import JointNets

NETS = ("depth", "pose", "flow")


class WeightAverage:
    """The averaged copy ``nets`` (eval mode, no gradients) of a :class:`JointNets`."""

    def __init__(self, source: JointNets, decay: float) -> None:
        if not 0.0 < decay < 1.0:
            raise ValueError(f"ema decay must be in (0, 1), got {decay}")
        self.decay = float(decay)
        self.nets: JointNets = copy.deepcopy(source).eval()
        for p in self.nets.parameters():
            p.requires_grad_(False)

    @torch.no_grad()
    def update(self, source: JointNets) -> None:
        """One step towards ``source``'s current weights."""
        for avg, w in zip(self.nets.parameters(), source.parameters()):
            avg.lerp_(w.detach(), 1.0 - self.decay)
        for avg, b in zip(self.nets.buffers(), source.buffers()):
            avg.copy_(b)

    def state_dict(self) -> dict[str, Any]:
        """``{net: state_dict}`` on the CPU."""
        return {n: {k: v.detach().cpu() for k, v in getattr(self.nets, n).state_dict().items()} for n in NETS}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for n in NETS:
            getattr(self.nets, n).load_state_dict(state[n])


def maybe_average(source: JointNets, decay: float) -> WeightAverage | None:
    """A :class:`WeightAverage` when ``decay > 0`` (the ``ema_decay`` param), else None."""
    return WeightAverage(source, decay) if decay > 0 else None
