"""The trainer's settings, built from the ``train`` stage's resolved params (defaults live there)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Mapping

from jdof_pipe.losses import JointLossConfig
from jdof_pipe.models import ModelConfig

_CONVERT = {"int": int, "float": float, "bool": bool, "str": str}


def cached_flow_target(method: str, flow_target: str) -> bool:
    """Whether L_flow's target is a cached flow entry (``initial`` / ``cached``; only the paper's
    method has L_flow). The one statement of that rule; the policy is :mod:`.flow_target`."""
    return method == "paper" and flow_target in ("cached", "initial")


@dataclass(frozen=True)
class TrainConfig:
    """One training run, field for field the ``train`` stage's params of the same names: their
    defaults, choices and meanings live only there (``stages/train.py`` PARAMS, checked by the
    manifest loader). ``refresh_every`` is in epochs (0 = never); ``checkpoint_every`` in optimiser
    steps (0 = only at epoch ends); ``max_steps_per_epoch`` None = the whole epoch; ``probe_samples``:
    the loss probe's size (:mod:`jdof_pipe.train.probe`; 0 = off); ``flow_target``:
    :mod:`jdof_pipe.train.flow_target`."""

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
    sample_log: bool
    tensorboard: str
    device: str
    amp: bool
    compile: bool
    seed_offset: int
    flow_weight_warmup_epochs: int
    smoothness_weight: float
    flow_target: str
    max_regions: int | None
    probe_samples: int
    depth_hold_steps: int
    lr_schedule: str
    ema_decay: float
    automask: bool
    flow_automask: float | None
    dynamic_depth: bool
    refresh_mode: str | None
    refresh_flow: str
    refresh_backward: bool
    depth_input: str
    mask_dynamic: bool

    @classmethod
    def from_params(cls, params: Mapping[str, Any], where: str = "stages.train.params") -> TrainConfig:
        """From the stage's resolved params (every field's key present; others are ignored), each
        converted to its field's type (YAML gives ``1`` for ``1.0``)."""
        values: dict[str, Any] = {}
        for f in fields(cls):
            if f.name not in params:
                raise KeyError(f"train param {f.name!r} missing: pass the stage's resolved params")
            raw = params[f.name]
            if f.name == "models":
                values[f.name] = ModelConfig.from_dict(raw, where=f"{where}.models")
            else:
                values[f.name] = None if raw is None else _CONVERT[str(f.type).replace(" | None", "")](raw)
        return cls(**values)

    @property
    def uses_cached_flow(self) -> bool:
        """L_flow's target is a cached flow entry (:class:`jdof_pipe.train.flow_target.FlowTarget`)."""
        return cached_flow_target(self.method, self.flow_target)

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
                               automask=self.automask, dynamic_depth=self.dynamic_depth,
                               flow_automask=self.flow_automask)
