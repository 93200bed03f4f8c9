"""The ``train`` stage's outputs, written through the part writer once training is over.

``checkpoint.pt`` (kind train: weights, optimisers, schedulers, RNG, state), ``flownet.pt`` (kind
flownet), ``metrics.csv``, ``curves.png``, ``summary.json`` and, when TensorBoard events were written,
``tb/events.out.tfevents.jdof``.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from jdof_pipe.checkpoint import save_checkpoint, save_flownet
from jdof_pipe.models import JointNets
from jdof_pipe.stage import PartWriter
from jdof_pipe.train.config import TrainConfig
from jdof_pipe.train.tensorboard_log import merge_events
from jdof_pipe.train.metrics_log import LOSS_TERMS, read_metrics
from jdof_pipe.train.plots import draw_curves
from jdof_pipe.train.state import TrainState


def epoch_means(rows: Sequence[dict[str, Any]]) -> dict[int, dict[str, float]]:
    """``{epoch: {column: mean}}`` over the numeric columns of the metrics rows."""
    out: dict[int, dict[str, float]] = {}
    for epoch in sorted({r["epoch"] for r in rows}):
        sel = [r for r in rows if r["epoch"] == epoch]
        out[epoch] = {k: float(np.mean([r[k] for r in sel])) for k in sel[0]
                      if k not in ("epoch", "step", "mask_entry") and isinstance(sel[0][k], float)}
    return out


def summary(rows: Sequence[dict[str, Any]], state: TrainState, cfg: TrainConfig,
            probe: dict[str, Any] | None = None) -> dict[str, Any]:
    """What ``summary.json`` holds (also copied into the entry's meta on completion); ``probe``:
    the loss probe's record (:mod:`jdof_pipe.train.probe`), None when it was off."""
    means = epoch_means(rows)
    first, last = (means[min(means)], means[max(means)]) if means else ({}, {})
    return {
        "method": cfg.method, "bilateral": cfg.bilateral, "epochs": cfg.epochs, "steps": state.step,
        "first_epoch": first, "final_epoch": last, "per_epoch": {str(e): m for e, m in means.items()},
        "mask_entries": dict(state.mask_history), "produces": [list(p) for p in state.produces],
        "probe": probe,
    }


def write_outputs(writer: PartWriter, payload: dict[str, Any], nets: JointNets, state: TrainState,
                  cfg: TrainConfig, work: Path, probe: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write every output file; returns the summary (``probe``: see :func:`summary`)."""
    save_checkpoint(writer.path("checkpoint.pt"), "train", payload)
    save_flownet(writer.path("flownet.pt"), nets.flow, cfg.models, info={"steps": state.step, "method": cfg.method})
    shutil.copyfile(work / "metrics.csv", writer.path("metrics.csv"))
    if cfg.sample_log:
        shutil.copyfile(work / "samples.csv", writer.path("samples.csv"))
    rows = read_metrics(work / "metrics.csv")
    terms = [t for t in LOSS_TERMS if any(r[t] != 0.0 for r in rows)] or list(LOSS_TERMS)
    draw_curves(rows, writer.path("curves.png"), terms)
    merge_events(work / "tb", writer)
    info = summary(rows, state, cfg, probe)
    writer.path("summary.json").write_text(json.dumps(info, indent=1, sort_keys=True) + "\n")
    return info
