"""Which SLURM tasks a stage needs: one array task per missing part (or per shard of parts).

Array task ids *are* shard indices: task ``i`` runs ``jdof-pipe run STAGE --shard-index i
--num-shards N`` and so builds exactly the parts whose index ``j`` has ``j % N == i``. ``N`` is the
part count (one part per task), or ``resources.num_shards`` when the manifest caps the array. Only
the tasks owning at least one missing part are submitted.

A stage whose part list cannot be known yet (its inputs are still to be built by earlier jobs) gets
tasks ``0..N-1`` with ``N = resources.num_shards``, else the part count (or estimate) of its largest
input — exact for per-shard stages such as ``flow`` and ``segment``. Any ``N`` is *correct* (a task
with no part of its own builds nothing; one with several builds them in turn); ``N`` only sets the
parallelism.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

from jdof_pipe.manifest.model import Manifest
from jdof_pipe.resolve import Node


@dataclass(frozen=True)
class TaskPlan:
    """``kind``: ``array`` (sharded stage), ``single`` (one plain task: an unsharded stage, or
    only ``finalize`` left) or ``distributed`` (``srun torchrun``). ``tasks`` are the array task ids;
    ``n_parts`` is None when the part list is not known at submit time."""

    kind: str
    num_shards: int
    tasks: tuple[int, ...]
    n_parts: int | None
    missing: tuple[str, ...]

    @property
    def width(self) -> int:
        """What a downstream stage with an unknown part list takes as its estimate."""
        return self.n_parts if self.n_parts is not None else self.num_shards


def known_parts(node: Node, nodes: Mapping[str, Node], manifest: Manifest) -> list[str] | None:
    """The entry's recorded parts, else the stage's ``parts(ctx)`` when every input is complete,
    else None (a stage's ``parts`` may read its inputs, which would be absent or partial)."""
    meta = None if node.entry.meta_problem() else node.entry.meta()
    if meta is not None:
        return list(meta["parts"])
    inputs = {role: nodes[up].entry for role, up in node.inputs.items()}
    if not all(e.is_complete() for e in inputs.values()):
        return None
    from jdof_pipe.runner import make_context

    return list(node.stage.parts(make_context(node, inputs, manifest)))


def plan_tasks(node: Node, nodes: Mapping[str, Node], manifest: Manifest,
               widths: Mapping[str, int]) -> TaskPlan:
    """The tasks for ``node``'s missing work; ``widths[stage]`` = upstream :attr:`TaskPlan.width`."""
    parts = known_parts(node, nodes, manifest)
    done = node.entry.done_parts()
    missing = tuple(p for p in parts if p not in done) if parts is not None else ()
    n_parts = len(parts) if parts is not None else None
    if node.stage.distributed or not node.stage.sharded:
        return TaskPlan("distributed" if node.stage.distributed else "single", 1, (), n_parts, missing)
    if parts is None:
        n = node.resources.num_shards or max((widths.get(up, 1) for up in node.inputs.values()), default=1)
        return TaskPlan("array", n, tuple(range(n)), None, ())
    if not missing:  # every part is there but the entry is not complete: finalize is left
        return TaskPlan("single", 1, (), n_parts, ())
    n = min(node.resources.num_shards or len(parts), len(parts))
    owners = sorted({i % n for i, p in enumerate(parts) if p not in done})
    return TaskPlan("array", n, tuple(owners), n_parts, missing)


def compress_ids(ids: tuple[int, ...] | list[int]) -> str:
    """``[0, 1, 2, 5, 7, 8]`` -> ``"0-2,5,7-8"`` (SLURM's ``--array`` index syntax)."""
    out: list[str] = []
    run: list[int] = []
    for i in sorted(set(ids)):
        if run and i == run[-1] + 1:
            run.append(i)
            continue
        if run:
            out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
        run = [i]
    if run:
        out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
    return ",".join(out)
