"""Shared helpers of the evaluation tests: a tiny synthetic world, a stand-in ``train`` stage that
writes a tiny ``kind: train`` checkpoint, and a registry of the real stages around it."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import yaml

from jdof_pipe.checkpoint import config_to_dict, save_checkpoint
from jdof_pipe.manifest import load_manifest
from jdof_pipe.models import JointNets, ModelConfig
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.stage import Context, Param, PartWriter, Stage
from tests.helpers import STAGE_NETS

SYNTH = {"width": 128, "height": 48, "drives": 2, "frames_per_drive": 5, "flow2015_pairs": 3,
         "cityscapes_sequences": 0, "test_drives": 1, "parked_cars": 4, "oncoming_cars": 3, "lead_cars": 1}
TINY = STAGE_NETS
METRIC_COLUMNS = ("epoch", "step", "ph", "flow_dp", "flow_net", "smooth", "total")


def tiny_config() -> ModelConfig:
    return ModelConfig.from_dict(TINY)


def tiny_nets(seed: int) -> JointNets:
    torch.manual_seed(seed)
    return JointNets(tiny_config())


def save_train_checkpoint(path: Path, nets: JointNets, **extra: Any) -> None:
    models = {n: {k: v.detach().cpu() for k, v in getattr(nets, n).state_dict().items()}
              for n in ("depth", "pose", "flow")}
    save_checkpoint(path, "train", {"config": config_to_dict(nets.config), "models": models, **extra})


def _fake_train(ctx: Context, part: str, w: PartWriter) -> None:
    """Init weights from the run's seed (as the trainer does), then a deterministic nudge of every
    weight so that "trained" differs from "untrained"; metrics.csv with a falling loss; curves.png."""
    seed = ctx.seed + ctx.params["seed_offset"]
    nets = tiny_nets(seed)
    with torch.no_grad():
        for p in nets.parameters():
            p.mul_(1.5)
    save_train_checkpoint(w.path("checkpoint.pt"), nets)
    with open(w.path("metrics.csv"), "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(METRIC_COLUMNS)
        for step in range(1, 21):
            loss = 1.0 / step
            out.writerow([step // 10, step, loss, 0.5 * loss, 0.2 * loss, 0.01, 1.71 * loss])
    img = np.full((120, 240, 3), 255, np.uint8)
    pts = np.array([[10 + 11 * i, 10 + int(100 / (i + 1))] for i in range(20)], np.int32)
    cv2.polylines(img, [pts], False, (200, 60, 20), 2)
    cv2.imwrite(str(w.path("curves.png")), img)
    summary = {"method": "paper", "bilateral": True, "epochs": 2, "steps": 20,
               "first_epoch": {"ph": 0.3, "total": 0.5}, "final_epoch": {"ph": 0.06, "total": 0.1},
               "per_epoch": {"0": {"ph": 0.3, "total": 0.5}, "1": {"ph": 0.06, "total": 0.1}},
               "mask_entries": {}, "produces": [], "probe": None}
    w.path("summary.json").write_text(json.dumps(summary))


FAKE_TRAIN = Stage(
    name="train", version="test", doc="stand-in trainer", params={"seed_offset": Param(0, int, "seed offset")},
    outputs=["checkpoint.pt", "metrics.csv", "curves.png", "summary.json"], parts=lambda ctx: ["model"],
    run_part=_fake_train, inputs={"shards": "shard"}, sharded=False)


def registry() -> Registry:
    from stages import evaluate_depth, evaluate_flow, export_gt, flow, report, segment, shard, synth

    stages = [synth.STAGE, shard.STAGE, flow.STAGE, segment.STAGE, FAKE_TRAIN, export_gt.STAGE,
              evaluate_depth.STAGE, evaluate_flow.STAGE, report.STAGE]
    return Registry({s.name: s for s in stages})


def write_manifest(path: Path, stages: dict[str, Any], datasets: dict[str, Any] | None = None,
                   seed: int = 3, synth: dict[str, Any] | None = None, **top: Any) -> Path:
    """A manifest with the tiny synth world (``SYNTH`` updated by ``synth``), a shard at the world's
    own size, and ``stages``."""
    body = {"name": "evaltest", "seed": seed, "cache_root": "cache",
            "datasets": {"synthetic": {"format": "synth"}, **(datasets or {})},
            "stages": {"synth": {"params": {**SYNTH, **(synth or {})}},
                       "shard": {"params": {"dataset": "synthetic", "split": "demo/train_files.txt",
                                            "width": SYNTH["width"], "height": SYNTH["height"],
                                            "samples_per_shard": 4}},
                       **stages}, **top}
    path.write_text(yaml.safe_dump(body, sort_keys=False))
    return path


def quiet(_: str) -> None:
    pass


def run_stages(manifest: Path, targets: list[str], force: bool = False) -> dict:
    """Run ``targets`` in-process (workers=1, so monkeypatches apply); ``{stage: Node}``.
    ``force`` rebuilds the targets' entries (a test swapping the predictor keeps the same key)."""
    reg = registry()
    man = load_manifest(manifest, reg)
    run(man, reg, targets, workers=1, echo=quiet, force=force)
    return resolve(man, reg, targets)
