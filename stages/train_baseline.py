"""Stage ``train-baseline``: the monodepth2 baseline trained beside the paper's method in one run.

Inputs:    ``shards`` -> the ``shard`` stage's entry (the same shards as ``train``).
Params:    ``train``'s (``stages/train.py``), taken from the manifest's ``train`` section (the same
           budget: epochs, steps, batch, learning rates, widths, seed offset) with this section's
           values on top; ``method`` is not inherited and is ``monodepth2`` (no segmentation: min
           reprojection + auto-mask over t-1 and t+1, edge-aware smoothness), nor are ``mask_dynamic``,
           lambda (``flow_weight``, ``flow_weight_warmup_epochs``, ``flow_automask``) and the
           params of the paper's regions and their refresh (``PAPER_ONLY``), which monodepth2 does
           not use: changing one retrains the paper's method, not an identical monodepth2 (a
           ``mask_dynamic: true`` baseline sets its own refresh params in this section).
Outputs:   as ``train``: ``checkpoint.pt``, ``flownet.pt``, ``metrics.csv``, ``curves.png``, ``summary.json``.
           ``evaluate-depth`` scores it as model ``monodepth2`` when the manifest has this stage.
Resources: as ``train``.
"""

from __future__ import annotations

import dataclasses

from stages.train import PARAMS as TRAIN_PARAMS
from stages.train import STAGE as TRAIN

from jdof_pipe.stage import Param

PARAMS = {**TRAIN_PARAMS, "method": Param("monodepth2", str, "the baseline: monodepth2 (min reprojection + "
                                          "auto-mask over t-1 and t+1, smoothness)", choices=("monodepth2",))}

# the paper's regions (how many, how they train, what the DepthNet sees) and their refresh
PAPER_ONLY = ("max_regions", "dynamic_depth", "depth_input", "refresh_every", "refresh_mode", "refresh_flow",
              "refresh_backward")

STAGE = dataclasses.replace(
    TRAIN, name="train-baseline", version="1", params=PARAMS, params_from="train",
    not_inherited=("method", "mask_dynamic", "flow_weight", "flow_weight_warmup_epochs", "flow_automask",
                   *PAPER_ONLY),
    doc="the monodepth2 baseline at train's budget, on the same shards (evaluated as model monodepth2)",
)
