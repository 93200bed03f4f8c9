"""Networks out of a ``kind: train`` checkpoint, and freshly initialised twins of them.

A train checkpoint holds ``config`` (a ``ModelConfig`` dict) and ``models: {depth, pose, flow}``
state dicts (:mod:`jdof_pipe.train.checkpointing`). :func:`load_depthnet` is the DepthNet analogue
of :func:`jdof_pipe.checkpoint.load_flownet`, :func:`load_depth_pose` gives the DepthNet and the
PoseNet (the rigid flow of :mod:`jdof_pipe.flow.rigid`); :func:`untrained_nets` builds the nets a
training run with the same config and seed starts from (the "beats an untrained network" baseline).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from jdof_pipe.checkpoint import load_checkpoint
from jdof_pipe.errors import UserError
from jdof_pipe.models import DepthNet, FlowNet, JointNets, ModelConfig, PoseNet


@dataclass
class LoadedNets:
    """DepthNet and FlowNet in eval mode on ``device``, their config and the checkpoint's
    ``input_size`` ``(w, h)`` when it records one (None otherwise)."""

    depth: DepthNet
    flow: FlowNet
    config: ModelConfig
    input_size: tuple[int, int] | None


def _config(ck: dict[str, Any], path: Path) -> ModelConfig:
    if "config" not in ck or "models" not in ck:
        raise UserError(f"{path}: a train checkpoint must hold 'config' and 'models'")
    return ModelConfig.from_dict(ck["config"], where=f"{path}: config")


def _load_state(net: torch.nn.Module, state: Any, path: Path, name: str) -> None:
    try:
        net.load_state_dict(state)
    except (RuntimeError, TypeError, AttributeError) as exc:
        raise UserError(f"{path}: {name} weights from another architecture "
                        f"({str(exc).splitlines()[0][:160]})") from None


def _input_size(ck: dict[str, Any], path: Path) -> tuple[int, int] | None:
    size = ck.get("input_size")
    if size is None:
        return None
    if not (isinstance(size, (list, tuple)) and len(size) == 2 and all(isinstance(v, int) and v > 0 for v in size)):
        raise UserError(f"{path}: input_size must be [width, height], got {size!r}")
    return int(size[0]), int(size[1])


def _net(ck: dict[str, Any], cfg: ModelConfig, name: str, path: Path, device: str | torch.device) -> torch.nn.Module:
    """The ``models[name]`` net of a loaded train checkpoint, built from ``cfg``, eval mode, frozen."""
    models = ck["models"]
    if not isinstance(models, dict) or name not in models:
        raise UserError(f"{path}: checkpoint has no {name!r} weights under 'models'")
    if name == "pose":
        net: torch.nn.Module = PoseNet(cfg.pose.widths, cfg.pose.head_width)
    else:
        net = (DepthNet if name == "depth" else FlowNet)(getattr(cfg, name).widths, cfg.num_scales)
    _load_state(net, models[name], path, name)
    return net.to(device).eval().requires_grad_(False)


def load_nets(path: str | Path, device: str | torch.device = "cpu") -> LoadedNets:
    """DepthNet + FlowNet of a ``kind: train`` checkpoint; a wrong kind or architecture is a UserError."""
    path = Path(path)
    ck = load_checkpoint(path, kind="train")
    cfg = _config(ck, path)
    depth, flow = (_net(ck, cfg, name, path, device) for name in ("depth", "flow"))
    return LoadedNets(depth, flow, cfg, _input_size(ck, path))  # type: ignore[arg-type]


def load_depth_pose(path: str | Path, device: str | torch.device = "cpu") -> tuple[DepthNet, PoseNet, ModelConfig]:
    """DepthNet and PoseNet (eval mode, frozen) of a ``kind: train`` checkpoint and its config; another
    kind (e.g. a FlowNet-only ``flownet`` checkpoint) or architecture is a UserError naming the file."""
    path = Path(path)
    ck = load_checkpoint(path)
    if ck["kind"] != "train":
        raise UserError(f"{path}: a {ck['kind']!r} checkpoint holds no DepthNet and PoseNet (a 'train' "
                        "checkpoint does)")
    cfg = _config(ck, path)
    depth, pose = (_net(ck, cfg, name, path, device) for name in ("depth", "pose"))
    return depth, pose, cfg  # type: ignore[return-value]


def load_depthnet(path: str | Path, device: str | torch.device = "cpu") -> tuple[DepthNet, ModelConfig]:
    """The DepthNet of a ``kind: train`` checkpoint (eval mode) and its config."""
    nets = load_nets(path, device)
    return nets.depth, nets.config


def untrained_nets(config: ModelConfig, seed: int, device: str | torch.device = "cpu") -> LoadedNets:
    """The nets a training run starts from: ``torch.manual_seed(seed)`` then ``JointNets(config)``
    (what ``jdof_pipe.train.loop`` does). The global RNG state is left as it was."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        joint = JointNets(config)
    depth = joint.depth.to(device).eval().requires_grad_(False)
    flow = joint.flow.to(device).eval().requires_grad_(False)
    return LoadedNets(depth, flow, config, None)
