"""The study's time plan: optimiser steps per run times the measured seconds per step, plus overheads.

Steps of a run = ``epochs * min(ceil(samples / batch_size), max_steps_per_epoch)``, with
``samples`` the shard entry's training triplets when it is built (exact), otherwise counted from
the synth params (``(drives - test_drives) * (frames_per_drive - 2)``, x2 with stereo: approximate).
A paper-method step costs ``step_seconds.paper + copy_seconds * copies``, with ``copies`` the mean
k + 1 of the run's first masks (its segment entry's summary, when built; else 1). Refreshed masks
are taken to have as many regions: an upper bound while the FlowNet is weaker than DIS.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from jdof_pipe.ablation.expand import Run
from jdof_pipe.ablation.spec import Estimate
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve


@dataclass(frozen=True)
class Plan:
    samples: int | None
    exact: bool  # samples counted in the built shard entry
    steps: dict[str, int]  # run name -> optimiser steps
    seconds: dict[str, float]  # run name -> estimated seconds
    shared_seconds: float
    copies: dict[str, float | None] = field(default_factory=dict)  # paper runs: mean k + 1 (None: unknown)

    @property
    def total_seconds(self) -> float:
        return self.shared_seconds + sum(self.seconds.values())


def train_samples(manifest: Manifest, registry: Registry) -> tuple[int | None, bool]:
    """``(training triplets, exact)``; ``(None, False)`` when neither source can tell."""
    from jdof_pipe.data.shard_entry import shard_list

    shard = resolve(manifest, registry, ["shard"])["shard"]
    if shard.entry.is_complete():
        return sum(int(r["count"]) for r in shard_list(shard.entry)), True
    synth = registry.get("synth") if "synth" in registry.names() else None
    if synth is None or not any(d.format == "synth" for d in manifest.datasets.values()):
        return None, False
    p = {**synth.defaults(), **manifest.stage_params.get("synth", {})}
    n, test = int(p["drives"]), int(p["test_drives"])
    drives = n - test if n > test else n  # every drive trains when none is left over
    return drives * (p["frames_per_drive"] - 2) * (2 if p.get("stereo") else 1), False


def run_steps(run: Run, registry: Registry, samples: int) -> int:
    """Optimiser steps the run's training takes on ``samples`` triplets."""
    p = {**registry.get("train").defaults(), **run.manifest.stage_params.get("train", {})}
    per_epoch = -(-samples // int(p["batch_size"]))
    if p["max_steps_per_epoch"] is not None:
        per_epoch = min(per_epoch, int(p["max_steps_per_epoch"]))
    return int(p["epochs"]) * per_epoch


def mean_copies(run: Run, registry: Registry) -> float | None:
    """Mean masked copies per sample (k + 1) of the run's first masks; None when the run has no
    masks (monodepth2) or its segment entry is not built yet."""
    nodes = resolve(run.manifest, registry, ["train"])
    if "masks" not in nodes["train"].inputs or not nodes["segment"].entry.is_complete():
        return None
    summary = json.loads(nodes["segment"].entry.file("summary.json").read_text())
    return 1.0 + float(summary["mean_dynamic_regions"])


def plan(runs: list[Run], shared: Manifest, registry: Registry, est: Estimate) -> Plan:
    """The estimate for ``runs`` (seconds per step by the run's train method and mask copies)."""
    samples, exact = train_samples(shared, registry)
    steps, seconds, copies = {}, {}, {}
    train_defaults = registry.get("train").defaults()
    for r in runs:
        method = {**train_defaults, **r.manifest.stage_params.get("train", {})}["method"]
        steps[r.name] = run_steps(r, registry, samples) if samples is not None else 0
        per_step = est.step_seconds[method]
        if method == "paper":
            copies[r.name] = mean_copies(r, registry)
            per_step += est.copy_seconds * (copies[r.name] or 1.0)
        seconds[r.name] = steps[r.name] * per_step + est.overhead_seconds
    return Plan(samples, exact, steps, seconds, est.shared_seconds, copies)


def describe_plan(p: Plan, budget_minutes: float) -> str:
    """One paragraph: runs, steps, the estimate against the budget."""
    n = len(p.seconds)
    samples = "unknown" if p.samples is None else f"{p.samples}{'' if p.exact else ' (approx.)'}"
    total = p.total_seconds / 60
    verdict = "within" if total <= budget_minutes else "OVER"
    known = sorted({round(c, 1) for c in p.copies.values() if c is not None})
    copies = (f"; masked copies per sample {', '.join(map(str, known))}" if known else "") + (
        " (some masks not built yet: 1 assumed)" if any(c is None for c in p.copies.values()) else "")
    return (f"plan: {n} training runs, {sum(p.steps.values())} optimiser steps in all ({samples} training "
            f"triplets{copies}); estimated {total:.1f} min ({p.shared_seconds / 60:.1f} min shared stages), "
            f"{verdict} the {budget_minutes:g} min budget")
