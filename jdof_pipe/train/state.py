"""Where a training run stands: the counters and records a resume needs besides the weights."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any


@dataclass
class TrainState:
    """``epoch``: the epoch in progress (or the next one, after an epoch-end checkpoint);
    ``step``: optimiser steps taken in all; ``consumed``: samples of ``epoch`` each rank has
    trained on; ``reader``: the stream's ``state_dict`` at that point (None at an epoch start);
    ``mask_key``: the segment entry the current epoch reads; ``refreshed_for``: the last epoch a
    mask refresh was made for (-1: none); ``mask_history``: ``{epoch: segment key}``;
    ``produces``: ``[[stage, key], ...]`` entries made by refreshes; ``metrics_rows``: rows of
    the metrics log that belong to the checkpointed state (later ones are dropped on resume);
    ``probe_initial``: the loss probe's terms before the first step (:mod:`.probe`)."""

    epoch: int = 0
    step: int = 0
    consumed: int = 0
    reader: dict[str, Any] | None = None
    mask_key: str | None = None
    refreshed_for: int = -1
    mask_history: dict[str, str] = field(default_factory=dict)
    produces: list[list[str]] = field(default_factory=list)
    metrics_rows: int = 0
    probe_initial: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainState:
        return cls(**d)

    def start_epoch(self, epoch: int) -> None:
        """Move to the beginning of ``epoch``."""
        self.epoch, self.consumed, self.reader = epoch, 0, None
