"""The FlowNet warm-up's objectives and the metrics each logs per step (no torch: stages import it).

``photometric``: self-supervised (:mod:`.pretrain_loss`); ``distill``: regress a cached flow
(:mod:`.distill`). ``TERMS`` are the loss terms averaged per epoch in the stage's summary.
"""

from __future__ import annotations

OBJECTIVES = ("photometric", "distill")
TERMS = {"photometric": ("loss", "photometric", "smoothness", "occluded"),
         "distill": ("loss", "epe", "target_px")}


def metrics(objective: str) -> tuple[str, ...]:
    """The metrics columns of one step for ``objective``."""
    return ("epoch", "step", "samples", *TERMS[objective], "mean_u", "mean_v")
