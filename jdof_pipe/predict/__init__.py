"""Inference with a trained checkpoint: batched DepthNet / FlowNet predictors and ``jdof-pipe predict``."""

from jdof_pipe.predict.depth import DepthPredictor
from jdof_pipe.predict.flow import DisPredictor, FlowPredictor
from jdof_pipe.predict.load import LoadedNets, load_depthnet, load_nets, untrained_nets

__all__ = ["DepthPredictor", "DisPredictor", "FlowPredictor", "LoadedNets", "load_depthnet", "load_nets",
           "untrained_nets"]
