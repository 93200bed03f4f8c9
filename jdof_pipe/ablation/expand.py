"""Variant expansion: the study's manifests, derived in memory from the base manifest.

The *shared* manifest is the base manifest with the budget's stage overrides (``quick:`` for a
smoke run); each run's manifest adds one variant's ``train`` / ``segment`` overrides and the seed
(``train.seed_offset``). Everything upstream of ``train`` that a variant does not touch resolves to
the same cache key in every run, so the content-addressed cache computes it once.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping

from jdof_pipe.ablation.spec import AblationSpec, Budget, Overrides, Variant, variant_stage_value
from jdof_pipe.errors import UserError
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.registry import Registry


@dataclass(frozen=True)
class Row:
    """What a variant is, in the paper's terms: ``kind`` M (monodepth2) or S (segmentation), BiE
    on/off, ``min_area`` T_R (px at 352x1216; None for M) and ``min_area_px`` at the working size."""

    kind: str
    bilateral: bool
    min_area: int | None
    min_area_px: float | None


@dataclass(frozen=True)
class Run:
    """One training run of the study: a variant with one seed, and its derived manifest."""

    variant: Variant
    seed_offset: int
    row: Row
    manifest: Manifest

    @property
    def name(self) -> str:
        return f"{self.variant.id}@seed{self.seed_offset}"


def with_overrides(base: Manifest, overrides: Overrides) -> Manifest:
    """A copy of ``base`` whose stage params are updated by ``overrides`` (``base`` is untouched)."""
    params = {s: dict(p) for s, p in base.stage_params.items()}
    for stage, values in overrides.items():
        params.setdefault(stage, {}).update(values)
    return dataclasses.replace(base, stage_params=params)


def working_size(manifest: Manifest, registry: Registry) -> tuple[int, int]:
    """``(width, height)`` of the training images (the ``shard`` stage's resolved size)."""
    shard = registry.get("shard")
    p = {**shard.defaults(), **manifest.stage_params.get("shard", {})}
    return int(p["width"]), int(p["height"])


def describe(variant: Variant, manifest: Manifest, registry: Registry) -> Row:
    """The variant's :class:`Row` as the ``manifest`` (the shared one) resolves its params."""
    from jdof_pipe.segmentation import effective_min_area

    train, segment = registry.get("train").defaults(), registry.get("segment").defaults()
    base = manifest.stage_params
    method = variant_stage_value(variant, base, "train", "method", train["method"])
    bilateral = bool(variant_stage_value(variant, base, "train", "bilateral", train["bilateral"]))
    if method == "monodepth2":
        return Row("M", bilateral, None, None)
    min_area = int(variant_stage_value(variant, base, "segment", "min_area", segment["min_area"]))
    w, h = working_size(manifest, registry)
    return Row("S", bilateral, min_area, effective_min_area((h, w), min_area))


def shared_manifest(base: Manifest, budget: Budget) -> Manifest:
    return with_overrides(base, budget.stages)


def expand(base: Manifest, spec: AblationSpec, registry: Registry, quick: bool = False,
           only: tuple[str, ...] = ()) -> tuple[Manifest, list[Run]]:
    """``(shared manifest, runs)``: one run per variant (in the spec's order) and seed; ``only``
    restricts to those variant ids (unknown ids are a UserError)."""
    unknown = [v for v in only if v not in {x.id for x in spec.variants}]
    if unknown:
        raise UserError(f"{spec.path}: no variant {', '.join(map(repr, unknown))} "
                        f"(ids: {', '.join(v.id for v in spec.variants)})")
    budget = spec.budget(quick)
    shared = shared_manifest(base, budget)
    validate_stages(shared, registry, budget.stages)
    runs = []
    for variant in spec.variants:
        if only and variant.id not in only:
            continue
        row = describe(variant, shared, registry)
        for seed in budget.seeds:
            overrides = {s: dict(p) for s, p in variant.overrides.items()}
            overrides.setdefault("train", {})["seed_offset"] = seed
            m = with_overrides(shared, overrides)
            validate_stages(m, registry, overrides)
            runs.append(Run(variant, seed, row, m))
    return shared, runs


def validate_stages(manifest: Manifest, registry: Registry, overrides: Mapping[str, Any]) -> None:
    """The cross-field checks of every overridden stage (e.g. ``train.models``)."""
    for stage in overrides:
        st = registry.get(stage)
        if st.validate is not None:
            st.validate({**st.defaults(), **manifest.stage_params.get(stage, {})}, manifest)
