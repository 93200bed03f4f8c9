"""What an evaluation needs to know about a ``train`` cache entry: checkpoint, working size, seed."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from jdof_pipe.cache.entry import Entry
from jdof_pipe.cache.lineage import recorded_input
from jdof_pipe.errors import UserError


@dataclass(frozen=True)
class TrainedModel:
    """``checkpoint``: the entry's ``checkpoint.pt`` (kind train); ``size``: the working size
    ``(w, h)`` the nets were trained at; ``seed``: the run's init seed (manifest seed + the train
    stage's ``seed_offset``), which rebuilds the untrained starting point."""

    checkpoint: Path
    size: tuple[int, int]
    seed: int
    entry_key: str


def _shard_size(entry: Entry) -> tuple[int, int] | None:
    """``(w, h)`` of the shard entry recorded as ``entry``'s ``shards`` input, None if there is none."""
    shards = recorded_input(entry, "shards")
    params = (shards.meta() or {}).get("params", {}) if shards is not None else {}
    return (int(params["width"]), int(params["height"])) if "width" in params and "height" in params else None


def trained_model(entry: Entry, manifest_seed: int, width: int | None = None,
                  height: int | None = None) -> TrainedModel:
    """Describe a complete train entry. The working size is ``width``/``height`` when both are given,
    else the width/height of the shard entry it trained on (its ``shards`` input)."""
    ckpt = entry.file("checkpoint.pt")
    if not ckpt.is_file():
        raise UserError(f"{entry.path}: train entry has no checkpoint.pt")
    if (width is None) != (height is None):
        raise UserError("evaluation: give both width and height (or neither: the training size is used)")
    size = (int(width), int(height)) if width is not None and height is not None else None
    size = size or _shard_size(entry)
    if size is None:
        raise UserError(f"{entry.path}: cannot tell the working size the model was trained at "
                        "(no shards input recorded); set width and height")
    meta = entry.meta() or {}
    offset = int(meta.get("params", {}).get("seed_offset", 0))
    return TrainedModel(ckpt, size, int(manifest_seed) + offset, entry.key)
