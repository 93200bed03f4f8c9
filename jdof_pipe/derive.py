"""Build a stage's entry from inside another stage (e.g. the trainer refreshing its masks).

The trainer never imports a stage module: it names the stage, gives parameter overrides and the
input entries, and gets back an ordinary, complete cache entry (reused if it already exists).
"""

from __future__ import annotations

from typing import Any

from jdof_pipe.cache.entry import Entry
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import derived_node
from jdof_pipe.runner import run_node


def build_entry(manifest: Manifest, stage: str, overrides: dict[str, Any], inputs: dict[str, Entry], *,
                registry: Registry | None = None, shard_index: int = 0, num_shards: int = 1,
                workers: int = 1, wait_complete: bool = True) -> Entry:
    """Run ``stage`` with ``overrides`` on ``inputs``; with ``num_shards > 1`` (e.g. DDP ranks) each
    caller builds its share and, when ``wait_complete``, builds whatever is still missing after that
    (parts under another rank's lock are waited for, not rebuilt)."""
    registry = registry or Registry.from_entry_points()
    node = derived_node(manifest, registry, stage, overrides, inputs)
    run_node(node, inputs, manifest, shard_index=shard_index, num_shards=num_shards, workers=workers,
             pooled=False, echo=lambda _: None, registry=registry)
    if wait_complete and not node.entry.is_complete():
        run_node(node, inputs, manifest, workers=workers, pooled=False, echo=lambda _: None, registry=registry)
    return node.entry
