"""Run the study through the runner library: shared stages once, then each run's train and
evaluations, then its record (``ablation.json``'s content, see :func:`run_study`)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable

from jdof_pipe.ablation.collect import EVAL_STAGES, baselines, protocol, run_record, shared_record
from jdof_pipe.ablation.estimate import describe_plan, plan
from jdof_pipe.ablation.expand import Run, expand, working_size
from jdof_pipe.machine import machine_info
from jdof_pipe.ablation.spec import AblationSpec
from jdof_pipe.cache.entry import now_iso
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import Node, resolve
from jdof_pipe.runner import run as run_stages

Echo = Callable[[str], None]
SHARED_STAGES = ("shard", "flow", "export-gt")  # and synth upstream: nothing a variant changes
BUDGET_KEYS = ("epochs", "max_steps_per_epoch", "batch_size", "lr_depth", "lr_pose", "lr_flow", "refresh_every",
               "models", "flow_weight", "smoothness_weight", "lr_step_epochs")


def _budget(shared: Manifest, registry: Registry) -> dict[str, Any]:
    train = {**registry.get("train").defaults(), **shared.stage_params.get("train", {})}
    synth = {**registry.get("synth").defaults(), **shared.stage_params.get("synth", {})}
    return {"train": {k: train[k] for k in BUDGET_KEYS if k in train},
            "synth": {k: synth[k] for k in ("width", "height", "drives", "frames_per_drive", "test_drives")}}


def _threads(threads: int | None) -> int:
    import torch

    if threads:
        torch.set_num_threads(threads)
    return torch.get_num_threads()


def run_study(base: Manifest, spec: AblationSpec, registry: Registry, *, quick: bool = False,
              only: tuple[str, ...] = (), workers: int | None = None, threads: int | None = None,
              echo: Echo = print) -> tuple[dict[str, Any], list[Run]]:
    """Build every entry the study needs (complete ones are reused) and return ``(results, runs)``.

    ``threads``: torch threads while training (default ``ablation.threads``, else torch's own;
    restored afterwards)."""
    import torch

    before = torch.get_num_threads()
    try:
        return _study(base, spec, registry, quick, only, workers, _threads(threads or spec.threads), echo)
    finally:
        torch.set_num_threads(before)


def _study(base: Manifest, spec: AblationSpec, registry: Registry, quick: bool, only: tuple[str, ...],
           workers: int | None, threads: int, echo: Echo) -> tuple[dict[str, Any], list[Run]]:
    t_start, started = time.perf_counter(), now_iso()
    shared, runs = expand(base, spec, registry, quick, only)
    budget = spec.budget(quick)
    t0 = time.perf_counter()
    run_stages(shared, registry, list(SHARED_STAGES), workers=workers, echo=_quiet)
    for r in runs:  # the first masks of each T_R (shared by its BiE rows): their regions size the plan
        if r.row.kind == "S":
            run_stages(r.manifest, registry, ["segment"], workers=workers, echo=_quiet)
    shared_wall = time.perf_counter() - t0
    the_plan = plan(runs, shared, registry, budget.estimate)
    echo(describe_plan(the_plan, budget.budget_minutes))
    echo(f"shared stages (synth, shard, DIS flow, GT, first masks): {shared_wall:.0f} s")
    records: dict[str, list[dict[str, Any]]] = {v.id: [] for v in spec.variants}
    first: dict[str, Node] = {}
    spent = planned = 0.0  # the remaining estimate is scaled by measured / planned so far
    for i, r in enumerate(runs, 1):
        _threads(threads)  # a stage run in this process (the mask refresh's flow) may have changed it
        nodes, rec = _run_one(r, registry, workers)
        records[r.variant.id].append(rec)
        first = first or nodes
        spent += rec["train_seconds"] + rec["eval_seconds"]
        planned += the_plan.seconds[r.name]
        left = sum(the_plan.seconds[x.name] for x in runs[i:]) * (spent / planned if planned else 1.0)
        t_r = f" T_R={r.row.min_area}" if r.row.min_area is not None else ""
        echo(f"[{i}/{len(runs)}] {r.variant.label}{t_r} seed {r.seed_offset}: "
             f"AbsRel {rec['depth']['all']['abs_rel']:.4f}, EPE {rec['flow']['epe']:.3f}; {rec['wall_seconds']:.0f} s "
             f"({rec['steps']} steps, train {rec['train_seconds']:.0f} s); about {left / 60:.1f} min left")
    w, h = working_size(shared, registry)
    results = {
        "generated_by": "jdof-pipe ablation", "name": base.name, "manifest": shown_path(base.path), "quick": quick,
        "started": started, "seed": base.seed, "seeds": list(budget.seeds), "working_size": [w, h],
        "samples": the_plan.samples, "budget": _budget(shared, registry), "budget_minutes": budget.budget_minutes,
        "estimate_seconds": the_plan.total_seconds, "machine": machine_info(threads),
        "shared": {**shared_record(resolve(shared, registry, list(SHARED_STAGES))), "wall_seconds": shared_wall},
        "protocol": protocol(first), "baselines": baselines(first), "report_variant": spec.report_variant,
        "variants": [{"id": v.id, "label": v.label, **_row(runs, v.id), "overrides": v.overrides,
                      "runs": records[v.id]} for v in spec.variants if records[v.id]],
    }
    results["total_seconds"] = time.perf_counter() - t_start
    return results, runs


def _quiet(_: str) -> None:
    """The runner's per-stage lines are not shown (the study prints one line per run)."""


def _run_one(r: Run, registry: Registry, workers: int | None) -> tuple[dict[str, Node], dict[str, Any]]:
    """Train and evaluate one run (or find it cached); its nodes and record."""
    t0 = time.perf_counter()
    run_stages(r.manifest, registry, list(EVAL_STAGES), workers=workers, echo=_quiet)
    wall = time.perf_counter() - t0
    nodes = resolve(r.manifest, registry, list(EVAL_STAGES))
    return nodes, {"seed_offset": r.seed_offset, **run_record(nodes, wall)}


def shown_path(path: Path) -> str:
    """``path`` relative to the working directory when under it (the record stays machine-neutral)."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _row(runs: list[Run], vid: str) -> dict[str, Any]:
    row = next(r.row for r in runs if r.variant.id == vid)
    return {"kind": row.kind, "bilateral": row.bilateral, "min_area": row.min_area, "min_area_px": row.min_area_px}
