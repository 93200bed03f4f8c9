"""Which flow L_flow compares the DepthNet/PoseNet's synthesised flow with (train param
``flow_target``), the one home of that rule:

* ``flownet`` (the paper): the FlowNet's own finest output; no cached flow is read;
* ``initial``: the flow entry behind the run's first masks, for the whole run (a stable target
  while the FlowNet is still poor);
* ``cached``: the flow entry behind the masks in use; after a mask refresh, the refresh's flow.

Only the paper's method has L_flow; for ``monodepth2`` every answer is None.
"""

from __future__ import annotations

from dataclasses import dataclass

from jdof_pipe.cache.entry import Entry
from jdof_pipe.train.config import TrainConfig, cached_flow_target
from jdof_pipe.train.refresh import flow_of


@dataclass(frozen=True)
class FlowTarget:
    """The policy for one run: ``kind`` (``TrainConfig.flow_target``: one of the stage param's choices),
    ``method`` and the run's first mask entry ``first_masks`` (None without masks)."""

    kind: str
    method: str
    first_masks: Entry | None

    @classmethod
    def of(cls, cfg: TrainConfig, first_masks: Entry | None) -> "FlowTarget":
        return cls(cfg.flow_target, cfg.method, first_masks)

    @property
    def cached(self) -> bool:
        """True when L_flow's target is a cached flow entry (``initial`` or ``cached``)."""
        return cached_flow_target(self.method, self.kind)

    def first(self) -> Entry | None:
        """The cached flow of the run's start (the loss probe's too)."""
        return flow_of(self.first_masks) if self.cached and self.first_masks is not None else None

    def at(self, masks: Entry | None) -> Entry | None:
        """The cached flow while training on ``masks`` (a resumed run: the masks it had reached)."""
        behind = self.first_masks if self.kind == "initial" else masks
        return flow_of(behind) if self.cached and behind is not None else None

    def after_refresh(self, current: Entry | None, refreshed_flow: Entry) -> Entry | None:
        """The cached flow once a refresh has built ``refreshed_flow`` (``current`` before it)."""
        return refreshed_flow if self.cached and self.kind == "cached" else current
