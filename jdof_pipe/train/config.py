"""The trainer's settings, built from the ``train`` stage's resolved params (defaults live there)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from jdof_pipe.errors import UserError
from jdof_pipe.losses import JointLossConfig
from jdof_pipe.models import ModelConfig

METHODS = ("paper", "monodepth2")
DEVICES = ("auto", "cpu", "cuda")
FLOW_TARGETS = ("flownet", "cached", "initial")


@dataclass(frozen=True)
class TrainConfig:
    """One training run. ``refresh_every`` is in epochs (0 = never); ``checkpoint_every`` in
    optimiser steps (0 = only at epoch ends); ``max_steps_per_epoch`` None = the whole epoch;
    ``probe_samples``: the loss probe's size (:mod:`jdof_pipe.train.probe`; 0 = off)."""

    method: str
    bilateral: bool
    models: ModelConfig
    epochs: int
    batch_size: int
    lr_depth: float
    lr_pose: float
    lr_flow: float
    lr_step_epochs: int
    lr_gamma: float
    flow_weight: float
    refresh_every: int
    checkpoint_every: int
    max_steps_per_epoch: int | None
    num_workers: int
    device: str
    amp: bool
    seed_offset: int
    flow_weight_warmup_epochs: int = 0
    smoothness_weight: float = 0.0
    flow_target: str = "flownet"
    max_regions: int | None = None
    probe_samples: int = 0
    depth_hold_steps: int = 0
    lr_schedule: str = "step"
    ema_decay: float = 0.0
    automask: bool = False
    dynamic_depth: bool = True
    refresh_mode: str | None = None
    depth_input: str = "masked"
    mask_dynamic: bool = False

    @classmethod
    def from_params(cls, params: Mapping[str, Any], where: str = "stages.train.params") -> TrainConfig:
        """From the stage's resolved params (every key present); bad values are UserErrors."""
        if params["method"] not in METHODS:
            raise UserError(f"{where}.method: expected one of {METHODS}, got {params['method']!r}")
        if params["device"] not in DEVICES:
            raise UserError(f"{where}.device: expected one of {DEVICES}, got {params['device']!r}")
        flow_target = params.get("flow_target", "flownet")
        if flow_target not in FLOW_TARGETS:
            raise UserError(f"{where}.flow_target: expected one of {FLOW_TARGETS}, got {flow_target!r}")
        models = ModelConfig.from_dict(params["models"], where=f"{where}.models")
        return cls(
            method=params["method"], bilateral=bool(params["bilateral"]), models=models,
            epochs=int(params["epochs"]), batch_size=int(params["batch_size"]),
            lr_depth=float(params["lr_depth"]), lr_pose=float(params["lr_pose"]),
            lr_flow=float(params["lr_flow"]), lr_step_epochs=int(params["lr_step_epochs"]),
            lr_gamma=float(params["lr_gamma"]), flow_weight=float(params["flow_weight"]),
            refresh_every=int(params["refresh_every"]), checkpoint_every=int(params["checkpoint_every"]),
            max_steps_per_epoch=(None if params["max_steps_per_epoch"] is None
                                 else int(params["max_steps_per_epoch"])),
            num_workers=int(params["num_workers"]), device=params["device"], amp=bool(params["amp"]),
            seed_offset=int(params["seed_offset"]),
            flow_weight_warmup_epochs=int(params.get("flow_weight_warmup_epochs", 0)),
            smoothness_weight=float(params.get("smoothness_weight", 0.0)),
            flow_target=flow_target,
            max_regions=None if params.get("max_regions") is None else int(params["max_regions"]),
            probe_samples=int(params.get("probe_samples", 0)),
            depth_hold_steps=int(params.get("depth_hold_steps", 0)),
            lr_schedule=str(params["lr_schedule"]), ema_decay=float(params["ema_decay"]),
            automask=bool(params["automask"]), dynamic_depth=bool(params["dynamic_depth"]),
            refresh_mode=params["refresh_mode"], depth_input=str(params["depth_input"]),
            mask_dynamic=bool(params["mask_dynamic"]),
        )

    @property
    def uses_cached_flow(self) -> bool:
        """L_flow's target for DepthNet/PoseNet is a cached flow entry instead of the FlowNet's own
        output (the paper): the one behind the current masks (``cached``) or the flow stage's
        entry behind the first masks for the whole run (``initial``)."""
        return self.method == "paper" and self.flow_target in ("cached", "initial")

    @property
    def uses_masks(self) -> bool:
        """The paper's method trains on motion masks; the monodepth2 baseline only with ``mask_dynamic``."""
        return self.method == "paper" or self.mask_dynamic

    def refreshes_at(self, epoch: int) -> bool:
        """Whether the masks are refreshed before ``epoch`` starts (never before epoch 0)."""
        return self.uses_masks and self.refresh_every > 0 and epoch > 0 and epoch % self.refresh_every == 0

    def holds_depth(self, step: int) -> bool:
        """Whether the DepthNet's optimiser skips the step after ``step`` steps of the run: the first
        ``depth_hold_steps`` steps train PoseNet and FlowNet only (0 = the paper: never). Why: an
        untrained PoseNet's translation can point the wrong way (seed offset 2 of the demo: mostly
        vertical); its first step then shrinks it ~7x, and at the untrained ~0.2 m depth the
        photometric loss drives depth to its maximum within 8 steps, where the disparity sigmoid
        saturates and no gradient comes back. Held, the DepthNet keeps its depth while the pose
        aligns with the L_flow target (e.g. DIS)."""
        return step < self.depth_hold_steps

    def flow_weight_at(self, epoch: float) -> float:
        """lambda at fractional ``epoch`` (epoch index + fraction of its steps done): ramps linearly
        from 0 to ``flow_weight`` over ``flow_weight_warmup_epochs`` (0 = the paper: constant)."""
        if self.flow_weight_warmup_epochs <= 0:
            return self.flow_weight
        return self.flow_weight * min(1.0, max(0.0, epoch) / self.flow_weight_warmup_epochs)

    def loss_config(self, epoch: float | None = None) -> JointLossConfig:
        """The loss settings; ``epoch`` (fractional) applies the lambda warm-up, None = full lambda."""
        weight = self.flow_weight if epoch is None else self.flow_weight_at(epoch)
        return JointLossConfig(flow_weight=weight, smoothness_weight=self.smoothness_weight,
                               min_depth=self.models.min_depth, max_depth=self.models.max_depth,
                               automask=self.automask, dynamic_depth=self.dynamic_depth)
