"""Read one run's results back from its cache entries: metrics, steps, compute seconds.

Compute seconds come from the part markers (each part records how long it took to build), so a
rerun that finds everything cached still reports what the runs cost when they were built.
"""

from __future__ import annotations

import json
from typing import Any

from jdof_pipe.cache.entry import FINAL, Entry
from jdof_pipe.resolve import Node
from jdof_pipe.train.metrics_log import read_metrics

EVAL_STAGES = ("evaluate-depth", "evaluate-flow")


def entry_seconds(entry: Entry) -> float:
    """Seconds spent building ``entry``: the sum over its part markers (``finalize`` included)."""
    total = 0.0
    for part in [*entry.parts(), FINAL]:
        marker = entry.marker(part)
        if marker is not None:
            total += float(marker.get("seconds", 0.0))
    return total


def read_summary(entry: Entry) -> dict[str, Any]:
    return json.loads(entry.file("summary.json").read_text())


def depth_figures(model: dict[str, Any]) -> dict[str, Any]:
    """``{all, static, dynamic}`` metric dicts (static / dynamic None when no such pixels)."""
    return {part: model.get(part) for part in ("all", "static", "dynamic")}


def flow_figures(model: dict[str, Any]) -> dict[str, float | None]:
    """EPE and Fl-all (%) on all pixels with GT (the occ GT)."""
    occ = model.get("occ") or {}
    return {"epe": occ.get("epe"), "fl_all": occ.get("fl_all")}


def run_record(nodes: dict[str, Node], wall_seconds: float) -> dict[str, Any]:
    """What the study keeps of one run (its train and evaluation entries must be complete)."""
    train = nodes["train"].entry
    depth, flow = (read_summary(nodes[s].entry) for s in EVAL_STAGES)
    info = read_summary(train)
    entries = {s: nodes[s].key for s in ("train", *EVAL_STAGES)}
    if "masks" in nodes["train"].inputs:
        entries["segment"] = nodes["segment"].key
    train_s = entry_seconds(train)
    steps = int(info.get("steps", 0))
    rows = read_metrics(train.file("metrics.csv"))
    copies = sum(float(r["regions_per_sample"]) for r in rows) / len(rows) if rows else None
    return {
        "entries": entries, "wall_seconds": wall_seconds, "train_seconds": train_s, "steps": steps,
        "seconds_per_step": train_s / steps if steps else None, "mean_copies": copies,
        "eval_seconds": sum(entry_seconds(nodes[s].entry) for s in EVAL_STAGES),
        "depth": depth_figures(depth["models"]["trained"]), "flow": flow_figures(flow["models"]["trained"]),
        "final_epoch": info.get("final_epoch", {}),
    }


def baselines(nodes: dict[str, Node]) -> dict[str, Any]:
    """The untrained nets, the constant depth and OpenCV DIS, where the run's evaluations computed them (the study
    takes them from its first run: the untrained nets are that run's initial weights)."""
    depth, flow = (read_summary(nodes[s].entry) for s in EVAL_STAGES)
    out: dict[str, Any] = {}
    if "untrained" in depth["models"]:
        untrained_flow = flow["models"].get("untrained")
        out["untrained"] = {"depth": depth_figures(depth["models"]["untrained"]),
                            "flow": flow_figures(untrained_flow) if untrained_flow else None}
    if "constant" in depth["models"]:  # a constant depth, median-scaled: the floor any net must beat
        out["constant"] = {"depth": depth_figures(depth["models"]["constant"]), "flow": None}
    if "dis" in flow["models"]:
        out["dis"] = {"depth": None, "flow": flow_figures(flow["models"]["dis"])}
    return out


def protocol(nodes: dict[str, Node]) -> dict[str, Any]:
    """The depth protocol and frame / pair counts the evaluations used."""
    depth, flow = (read_summary(nodes[s].entry) for s in EVAL_STAGES)
    return {"depth": depth["protocol"], "gt_protocol": depth["gt_protocol"], "depth_frames": depth["frames"],
            "flow_pairs": flow["samples"], "flow_dataset": flow["dataset"]}


def shared_record(nodes: dict[str, Node]) -> dict[str, Any]:
    """Keys and build seconds of the shared entries (synth, shard, flow, export-gt)."""
    return {"entries": {n: node.key for n, node in nodes.items()},
            "seconds": sum(entry_seconds(node.entry) for node in nodes.values())}
