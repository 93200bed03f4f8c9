"""Network width configurations: a dataclass built from a preset name and/or a manifest dict.

Presets: ``paper`` (three nets total ~93.2 M parameters, the paper's count: DepthNet and FlowNet
are 5-level U-Nets 64-128-256-512-1152, PoseNet is full VGG-16 + a 256-wide head, so ImageNet
weights load) and ``demo`` (narrow nets that train on a laptop CPU at 128x416; its VGG widths are
reduced, so ImageNet weights do not apply).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any, Mapping

from jdof_pipe.errors import UserError
from jdof_pipe.models.vgg import VGG16_WIDTHS


@dataclass(frozen=True)
class UNetConfig:
    """Per-level encoder widths; level i runs at 1 / 2**i of the input resolution."""

    widths: tuple[int, ...] = (64, 128, 256, 512, 1152)


@dataclass(frozen=True)
class PoseConfig:
    """VGG-16 block widths (5 blocks) and the pose head's width."""

    widths: tuple[int, ...] = VGG16_WIDTHS
    head_width: int = 256


@dataclass(frozen=True)
class ModelConfig:
    """All three nets. ``num_scales`` disparity / flow outputs; depth range for ``disp_to_depth``."""

    depth: UNetConfig = field(default_factory=UNetConfig)
    flow: UNetConfig = field(default_factory=UNetConfig)
    pose: PoseConfig = field(default_factory=PoseConfig)
    num_scales: int = 4
    min_depth: float = 0.1
    max_depth: float = 100.0

    @classmethod
    def from_dict(cls, spec: Mapping[str, Any] | str | None, where: str = "models") -> ModelConfig:
        """Build from ``{"preset": "demo", "depth": {"widths": [...]}, "num_scales": 4, ...}``
        (keys other than ``preset`` override the preset), a preset name, or None (= ``paper``).
        ``where`` names the manifest key in error messages.
        """
        if spec is None or isinstance(spec, str):
            spec = {"preset": spec or "paper"}
        if not isinstance(spec, Mapping):
            raise UserError(f"{where}: expected a mapping, got {type(spec).__name__}")
        name = spec.get("preset", "paper")
        if name not in PRESETS:
            raise UserError(f"{where}.preset: unknown preset {name!r} (one of {', '.join(PRESETS)})")
        cfg = PRESETS[name]
        overrides: dict[str, Any] = {}
        for key, value in spec.items():
            if key == "preset":
                continue
            if key in ("depth", "flow"):
                overrides[key] = _sub(UNetConfig, getattr(cfg, key), value, f"{where}.{key}")
            elif key == "pose":
                overrides[key] = _sub(PoseConfig, cfg.pose, value, f"{where}.pose")
            elif key == "num_scales":
                overrides[key] = _int(value, f"{where}.{key}")
            elif key in ("min_depth", "max_depth"):
                if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
                    raise UserError(f"{where}.{key}: expected a positive number, got {value!r}")
                overrides[key] = float(value)
            else:
                raise UserError(f"{where}.{key}: unknown key (expected preset, depth, flow, pose, "
                                "num_scales, min_depth, max_depth)")
        cfg = replace(cfg, **overrides)
        cfg.check(where)
        return cfg

    def check(self, where: str = "models") -> None:
        """Raise :class:`UserError` when the widths cannot give ``num_scales`` outputs."""
        if self.num_scales < 1:
            raise UserError(f"{where}.num_scales: must be >= 1, got {self.num_scales}")
        for key in ("depth", "flow"):
            levels = len(getattr(self, key).widths)
            if levels - 1 < self.num_scales:
                raise UserError(f"{where}.{key}.widths: {levels} levels give at most {levels - 1} "
                                f"output scales, num_scales is {self.num_scales}")
        if len(self.pose.widths) != 5:
            raise UserError(f"{where}.pose.widths: VGG-16 has 5 blocks, got {len(self.pose.widths)}")
        if self.min_depth >= self.max_depth:
            raise UserError(f"{where}: min_depth {self.min_depth} must be below max_depth {self.max_depth}")


def _int(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise UserError(f"{where}: expected a positive integer, got {value!r}")
    return value


def _sub(kind: type, base: Any, value: Any, where: str) -> Any:
    if not isinstance(value, Mapping):
        raise UserError(f"{where}: expected a mapping, got {value!r}")
    names = {f.name for f in fields(kind)}
    out: dict[str, Any] = {}
    for key, item in value.items():
        if key not in names:
            raise UserError(f"{where}.{key}: unknown key (expected {', '.join(sorted(names))})")
        if key == "widths":
            if not isinstance(item, (list, tuple)) or not item:
                raise UserError(f"{where}.widths: expected a list of positive integers, got {item!r}")
            out[key] = tuple(_int(w, f"{where}.widths") for w in item)
        else:
            out[key] = _int(item, f"{where}.{key}")
    return replace(base, **out)


PRESETS: dict[str, ModelConfig] = {
    "paper": ModelConfig(),
    "demo": ModelConfig(
        depth=UNetConfig((4, 8, 16, 32, 64)),
        flow=UNetConfig((4, 8, 16, 32, 64)),
        pose=PoseConfig(widths=(8, 16, 32, 64, 64), head_width=64),
    ),
}
