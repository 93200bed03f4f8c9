"""OpenCV DIS optical flow: no training needed; the cold-start source of the first motion masks.

A preset fixes every DIS setting; :data:`OPTIONS` can override each one (``None`` keeps the
preset's). The ``flow`` stage exposes them as ``dis_<option>`` params. What they do (OpenCV's
``DISOpticalFlow``): DIS tracks ``patch_size`` px patches placed every ``patch_stride`` px by
``iterations`` inverse-compositional gradient-descent steps per pyramid level, from the coarsest
level down to ``finest_scale`` (0 = full resolution; ``medium`` stops at 1, i.e. half resolution,
and upsamples), then ``refine_iterations`` of variational refinement (smoothness weight
``refine_alpha``, gradient constancy ``refine_gamma``, colour constancy ``refine_delta``).
``mean_normalization`` subtracts each patch's mean intensity: robust to lighting changes, but it
also discards the patch's brightness, which is most of what a flat car panel has.

Why the synthetic demo overrides ``medium`` (``benchmarks/segment_iou.py``): at 416 x 128 a car is
20-60 px wide, and ``medium``'s 8 px patches, half-resolution finest level and mean normalisation
smear each car's flow into its surroundings, so its outline disappears from the flow.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np

from jdof_pipe.errors import UserError

PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}

# option -> (OpenCV setter, type, minimum); None = no minimum
OPTIONS: dict[str, tuple[str, type, float | None]] = {
    "finest_scale": ("setFinestScale", int, 0),
    "patch_size": ("setPatchSize", int, 1),
    "patch_stride": ("setPatchStride", int, 1),
    "iterations": ("setGradientDescentIterations", int, 1),
    "refine_iterations": ("setVariationalRefinementIterations", int, 0),
    "refine_alpha": ("setVariationalRefinementAlpha", float, 0),
    "refine_gamma": ("setVariationalRefinementGamma", float, 0),
    "refine_delta": ("setVariationalRefinementDelta", float, 0),
    "mean_normalization": ("setUseMeanNormalization", bool, None),
}


class DisFlow:
    """``flow(cur, nxt) -> (H, W, 2) float32``: forward flow t -> t+1 in pixels (DESIGN §4).

    preset: a key of :data:`PRESETS`; options: overrides, names from :data:`OPTIONS` (None values
    keep the preset's). Raises :class:`UserError` for an unknown option or a bad value.
    """

    def __init__(self, preset: str = "medium", **options: Any) -> None:
        if preset not in PRESETS:
            raise UserError(f"DIS: preset must be one of {tuple(PRESETS)}, got {preset!r}")
        self._dis = cv2.DISOpticalFlow_create(PRESETS[preset])
        self.options = {k: v for k, v in options.items() if v is not None}
        for name, value in self.options.items():
            setter, kind, minimum = _option(name)
            if kind is bool:
                ok = isinstance(value, bool)
            else:
                ok = isinstance(value, (int, float) if kind is float else int) and not isinstance(value, bool)
                ok = ok and (minimum is None or value >= minimum)
            if not ok:
                need = f"{kind.__name__}" + (f" >= {minimum}" if minimum is not None and kind is not bool else "")
                raise UserError(f"DIS option {name}: expected {need}, got {value!r}")
            getattr(self._dis, setter)(kind(value))
        if self._dis.getPatchStride() > self._dis.getPatchSize():
            raise UserError(f"DIS options: patch_stride ({self._dis.getPatchStride()}) must not exceed "
                            f"patch_size ({self._dis.getPatchSize()})")

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> DisFlow:
        """From ``flow`` stage params (``dis_preset`` and ``dis_<option>``; missing keys = the preset's)."""
        return cls(params.get("dis_preset", "medium"), **stage_options(params))

    def __call__(self, cur_rgb: np.ndarray, next_rgb: np.ndarray) -> np.ndarray:
        """``cur_rgb``, ``next_rgb``: (H, W, 3) uint8 RGB."""
        a = cv2.cvtColor(cur_rgb, cv2.COLOR_RGB2GRAY)
        b = cv2.cvtColor(next_rgb, cv2.COLOR_RGB2GRAY)
        return self._dis.calc(a, b, None).astype(np.float32, copy=False)


def _option(name: str) -> tuple[str, type, float | None]:
    if name not in OPTIONS:
        raise UserError(f"DIS: unknown option {name!r}; known: {', '.join(OPTIONS)}")
    return OPTIONS[name]


def stage_options(params: Mapping[str, Any]) -> dict[str, Any]:
    """The DIS overrides set in ``flow`` stage params: ``{option: value}`` for each non-None ``dis_<option>``."""
    return {k: params[f"dis_{k}"] for k in OPTIONS if params.get(f"dis_{k}") is not None}
