"""``plan --estimate``: project each stage's cost for the manifest's full size from what earlier runs
recorded (every part marker holds its wall ``seconds`` and ``cpu_seconds``).

The unit a stage is measured in:

* ``part`` for a sharded stage (shard, flow, segment, export-gt, evaluate-*): parts of one stage are
  the same size by construction (``samples_per_shard``, ``frames_per_part``), so a task costs a
  start-up (what the first part a process builds pays beyond the others: imports, a model's
  set-up) plus its parts at the mean of the others (the ``warm`` ones), and the run ends with the
  finalize step;
* ``step`` for a run that records its optimiser steps (train, train-baseline, flow-pretrain): the
  cost per step times the steps the manifest asks for (epochs x steps per epoch);
* ``run`` otherwise (report): what one run took.

The measurement comes from the manifest's own entry when it has done parts, else from the newest
complete entry of the same stage in the cache (e.g. a small trial run of the same pipeline). The
target size is the entry's part list when it can be known (:func:`known_parts`), else its sharded
upstream's part count. Wall time on ``nodes`` x ``cpus_per_node`` runs the parts in waves of as
many tasks as fit (``resources.cpus`` each, at most ``max_concurrent``); step and run costs are
the measuring machine's (no speed-up is assumed for other hardware).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

from jdof_pipe.cache.entry import FINAL, Entry
from jdof_pipe.cache.store import iter_entries
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.resolve import Node
from jdof_pipe.scheduler.tasks import known_parts


@dataclass(frozen=True)
class Measure:
    """What one entry recorded: ``count`` units of ``unit`` at ``wall`` / ``cpu`` seconds each,
    ``startup`` / ``startup_cpu`` seconds once per task (parts only), ``final`` seconds of its
    finalize step."""

    source: str
    unit: str
    count: int
    wall: float
    cpu: float
    final: float = 0.0
    startup: float = 0.0
    startup_cpu: float = 0.0


@dataclass(frozen=True)
class Estimate:
    stage: str
    measure: Measure | None
    units: int | None
    cpu_hours: float | None
    wall_seconds: float | None
    per_task_seconds: float | None  # one array task's (or the single task's) wall time


def _markers(entry: Entry) -> tuple[list[dict], dict | None]:
    parts = [m for p in sorted(entry.done_parts()) if (m := entry.marker(p))]
    return parts, entry.marker(FINAL)


def measure_entry(entry: Entry, sharded: bool) -> Measure | None:
    """The cost per unit ``entry`` recorded (None: no done part with timings)."""
    if entry.meta_problem() or entry.meta() is None:
        return None
    parts, final = _markers(entry)
    parts = [m for m in parts if "seconds" in m]
    if not parts:
        return None
    wall = sum(float(m["seconds"]) for m in parts)
    cpu = sum(_cpu(m) for m in parts)
    fin = float(final["seconds"]) if final and "seconds" in final else 0.0
    ref = f"{entry.stage}/{entry.key}"
    steps = ((entry.meta() or {}).get("summary") or {}).get("steps")
    if not sharded and isinstance(steps, int) and steps > 0:
        return Measure(ref, "step", steps, wall / steps, cpu / steps, fin)
    if not sharded:
        return Measure(ref, "run", 1, wall, cpu, fin)
    warm = [m for m in parts if m.get("warm", True)] or parts
    cold = [m for m in parts if not m.get("warm", True)]
    per, per_cpu = _mean([float(m["seconds"]) for m in warm]), _mean([_cpu(m) for m in warm])
    startup = max(0.0, _mean([float(m["seconds"]) for m in cold]) - per) if cold else 0.0
    startup_cpu = max(0.0, _mean([_cpu(m) for m in cold]) - per_cpu) if cold else 0.0
    return Measure(ref, "part", len(parts), per, per_cpu, fin, startup, startup_cpu)


def _cpu(marker: dict) -> float:
    return float(marker.get("cpu_seconds", marker["seconds"]))


def _mean(values: list[float]) -> float:
    return sum(values) / len(values)


def measure(node: Node) -> Measure | None:
    """From the node's own entry, else the newest complete entry of its stage in the cache."""
    own = measure_entry(node.entry, node.stage.sharded)
    if own is not None and (own.unit != "step" or node.entry.is_complete()):
        return own
    others = [e for e in iter_entries(node.entry.root) if e.stage == node.name and e.key != node.key
              and not e.meta_problem() and e.is_complete()]
    others.sort(key=lambda e: str((e.meta() or {}).get("completed", "")), reverse=True)
    for e in others:
        found = measure_entry(e, node.stage.sharded)
        if found is not None:
            return found
    return None


def _triplets_per_part(shard: Node) -> float | None:
    """Triplets per shard part: the node's entry when complete, else a measured shard entry."""
    for e in [shard.entry] + [x for x in iter_entries(shard.entry.root) if x.stage == "shard"]:
        if e.meta_problem() or not e.is_complete():
            continue
        summary = (e.meta() or {}).get("summary") or {}
        if summary.get("triplets") and e.parts():
            return summary["triplets"] / len(e.parts())
    return None


def target_units(node: Node, nodes: Mapping[str, Node], manifest: Manifest, unit: str,
                 widths: Mapping[str, int]) -> int | None:
    """How many units the manifest's full run of ``node`` has (None: cannot tell yet)."""
    if unit == "run":
        return 1
    if unit == "part":
        parts = known_parts(node, nodes, manifest)
        if parts is not None:
            return len(parts)
        ups = [widths[u] for u in node.inputs.values() if u in widths]
        return max(ups) if ups else None
    p = node.params
    per_epoch = p.get("max_steps_per_epoch")
    if not per_epoch:
        shard = next((nodes[u] for u in node.inputs.values() if nodes[u].name == "shard"), None)
        per_part = _triplets_per_part(shard) if shard is not None else None
        n_parts = widths.get("shard") if shard is not None else None
        if per_part is None or n_parts is None or not p.get("batch_size"):
            return None
        per_epoch = math.ceil(per_part * n_parts / int(p["batch_size"]))
    epochs = int(p.get("epochs", 1) or 1)
    total = epochs * int(per_epoch)
    return min(total, int(p["max_steps"])) if p.get("max_steps") else total


def project(node: Node, m: Measure | None, units: int | None, nodes_n: int, cpus_per_node: int) -> Estimate:
    """CPU-hours and wall time of ``units`` units on ``nodes_n`` x ``cpus_per_node``."""
    if m is None or units is None:
        return Estimate(node.name, m, units, None, None, None)
    cpu_hours = (m.cpu * units) / 3600.0
    if m.unit != "part":
        wall = m.wall * units + m.final
        return Estimate(node.name, m, units, cpu_hours, wall, wall)
    res = node.resources
    fit = max(1, nodes_n * max(1, cpus_per_node // max(1, res.cpus)))
    tasks = min(units, res.num_shards or units)
    concurrent = min(tasks, fit, res.max_concurrent or tasks)
    per_task = m.startup + math.ceil(units / tasks) * m.wall
    wall = math.ceil(tasks / concurrent) * per_task + m.final
    cpu_hours += tasks * m.startup_cpu / 3600.0
    return Estimate(node.name, m, units, cpu_hours, wall, per_task + m.final)


def estimate_all(nodes: Mapping[str, Node], manifest: Manifest, nodes_n: int = 1,
                 cpus_per_node: int = 1) -> list[Estimate]:
    """One :class:`Estimate` per stage, in the DAG's order."""
    out, widths = [], {}
    for name, node in nodes.items():
        m = measure(node)
        unit = m.unit if m is not None else ("part" if node.stage.sharded else "run")
        units = target_units(node, nodes, manifest, unit, widths)
        if node.stage.sharded:
            parts = units if unit == "part" else None
            if parts is not None:
                widths[name] = parts
        out.append(project(node, m, units, nodes_n, cpus_per_node))
    return out


def slurm_time(seconds: float, safety: float = 2.0, minimum: float = 600.0) -> str:
    """``HH:MM:SS`` of ``seconds`` x ``safety``, at least ``minimum`` (SLURM's --time)."""
    total = int(math.ceil(max(minimum, seconds * safety)))
    return f"{total // 3600:02d}:{total % 3600 // 60:02d}:{total % 60:02d}"
