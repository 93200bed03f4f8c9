"""The predictors an evaluation compares: the trained nets, optionally their untrained starting
point, and (flow) the DIS baseline. The stages call these factories; tests replace them."""

from __future__ import annotations

from typing import Callable

import torch

from jdof_pipe.evaluation.trained import TrainedModel
from jdof_pipe.device import resolve_device
from jdof_pipe.predict.depth import DepthPredictor
from jdof_pipe.predict.flow import DisPredictor, FlowPredictor
from jdof_pipe.predict.load import LoadedNets, load_nets, untrained_nets

DepthFn = Callable[[list], list]
FlowFn = Callable[[list], list]


def _nets(model: TrainedModel, device: torch.device, untrained: bool) -> dict[str, LoadedNets]:
    trained = load_nets(model.checkpoint, device)
    out = {"trained": trained}
    if untrained:
        out["untrained"] = untrained_nets(trained.config, model.seed, device)
    return out


def depth_predictors(model: TrainedModel, device: str, untrained: bool = False) -> dict[str, DepthFn]:
    """``{"trained": DepthPredictor, ["untrained": ...]}`` at the model's working size."""
    dev = resolve_device(device, where="evaluate-depth: device")
    return {name: DepthPredictor(n.depth, n.config.min_depth, n.config.max_depth, model.size, dev)
            for name, n in _nets(model, dev, untrained).items()}


def flow_predictors(model: TrainedModel, device: str, untrained: bool = False, dis: str | None = None,
                    scale: int = 0) -> dict[str, FlowFn]:
    """``{"trained": FlowPredictor, ["untrained": ...], ["dis": DisPredictor]}``."""
    dev = resolve_device(device, where="evaluate-flow: device")
    out: dict[str, FlowFn] = {name: FlowPredictor(n.flow, model.size, dev, scale)
                              for name, n in _nets(model, dev, untrained).items()}
    if dis:
        out["dis"] = DisPredictor(dis)
    return out
