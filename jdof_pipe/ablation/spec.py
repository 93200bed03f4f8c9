"""The manifest's ``ablation:`` section, parsed and checked (``FILE:LINE: key.path: problem``).

Layout (see ``manifests/ablation-synthetic.yaml``)::

    ablation:
      seeds: [0]                      # train seed_offset values; every variant trains once per seed
      report_variant: s-bie-3000      # whose pictures the study's report shows under the table
      budget_minutes: 60              # the target the time estimate is checked against
      threads: 1                      # torch threads for training (the CLI's --threads wins)
      estimate: {step_seconds: {paper: 0.5, monodepth2: 2.6}, copy_seconds: 2.5, overhead_seconds: 40,
                 shared_seconds: 60}
      variants:                       # table rows, in this order
        - {id: m, label: "M (w/o BiE)", train: {method: monodepth2, bilateral: false}}
        - {id: s-3000, label: "S (w/o BiE)", train: {bilateral: false}, segment: {min_area: 3000}}
      quick:                          # --quick: a CI smoke run of the same study
        budget_minutes: 5
        estimate: {...}
        stages: {synth: {params: {...}}, train: {params: {...}}}

A variant overrides ``train`` and ``segment`` params only: the data, the DIS flow, the GT and the
evaluation are shared, so the cache builds them once for the whole study.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from jdof_pipe.manifest.checker import Checker, check_param  # the manifest's own checker and messages
from jdof_pipe.manifest.yamlpos import load_yaml_with_lines
from jdof_pipe.registry import Registry

VARIANT_STAGES = ("train", "segment")
METHODS = ("paper", "monodepth2")
_ID = re.compile(r"^[a-z0-9][a-z0-9-]*$")
Overrides = dict[str, dict[str, Any]]  # stage -> {param: value}


@dataclass(frozen=True)
class Variant:
    """One row of the study: ``id`` (cache-safe), ``label`` (the paper's row name), ``overrides``."""

    id: str
    label: str
    overrides: Overrides = field(default_factory=dict)


@dataclass(frozen=True)
class Estimate:
    """Seconds per optimiser step by train method, plus ``copy_seconds`` per masked copy per sample
    for the paper method (a sample with k dynamic regions is k + 1 copies); per variant run outside
    the steps (start-up, mask refresh, the two evaluations); of the shared stages (synth, shard, DIS
    flow, GT)."""

    step_seconds: dict[str, float]
    overhead_seconds: float = 30.0
    shared_seconds: float = 60.0
    copy_seconds: float = 0.0


@dataclass(frozen=True)
class Budget:
    """What one run of the study (full or quick) uses: seeds, time target, stage overrides."""

    seeds: tuple[int, ...]
    budget_minutes: float
    estimate: Estimate
    stages: Overrides = field(default_factory=dict)


@dataclass(frozen=True)
class AblationSpec:
    path: Path
    variants: tuple[Variant, ...]
    report_variant: str
    full: Budget
    quick: Budget
    threads: int | None = None  # None: torch's default

    def budget(self, quick: bool) -> Budget:
        return self.quick if quick else self.full

    def variant(self, vid: str) -> Variant:
        return next(v for v in self.variants if v.id == vid)


def _num(ck: Checker, value: Any, keys: tuple[str, ...], minimum: float = 0.0) -> float:
    ck.typed(value, (float,), keys, f"a number >= {minimum:g}")
    if value < minimum:
        raise ck.fail(keys, f"expected a number >= {minimum:g}, got {value!r}")
    return float(value)


def _stage_params(ck: Checker, registry: Registry, stage: str, raw: Any, keys: tuple[str, ...]) -> dict[str, Any]:
    spec = registry.get(stage)
    params = ck.mapping(raw, keys)
    ck.known(params, list(spec.params), keys)
    for k, v in params.items():
        check_param(ck, spec.params[k], v, keys + (str(k),))
    return dict(params)


def _estimate(ck: Checker, raw: Any, keys: tuple[str, ...], base: Estimate | None) -> Estimate:
    body = ck.mapping(raw, keys)
    ck.known(body, ["step_seconds", "copy_seconds", "overhead_seconds", "shared_seconds"], keys)
    steps = dict(base.step_seconds) if base else {}
    given = ck.mapping(body.get("step_seconds"), keys + ("step_seconds",))
    ck.known(given, list(METHODS), keys + ("step_seconds",))
    steps.update({m: _num(ck, v, keys + ("step_seconds", m)) for m, v in given.items()})
    missing = [m for m in METHODS if m not in steps]
    if missing:
        raise ck.fail(keys + ("step_seconds",), f"missing key(s) {', '.join(missing)} (seconds per step)")
    dflt = base or Estimate(steps)
    return Estimate(steps, *(_num(ck, body.get(k, getattr(dflt, k)), keys + (k,))
                             for k in ("overhead_seconds", "shared_seconds", "copy_seconds")))


def _seeds(ck: Checker, raw: Any, keys: tuple[str, ...]) -> tuple[int, ...]:
    if not isinstance(raw, list) or not raw:
        raise ck.fail(keys, f"expected a non-empty list of integers >= 0, got {raw!r}")
    for i, s in enumerate(raw):
        ck.typed(s, (int,), keys + (str(i),), "an integer >= 0")
        if s < 0:
            raise ck.fail(keys + (str(i),), f"expected an integer >= 0, got {s!r}")
    if len(set(raw)) != len(raw):
        raise ck.fail(keys, f"seeds repeat: {raw!r}")
    return tuple(raw)


def _variant(ck: Checker, registry: Registry, raw: Any, keys: tuple[str, ...]) -> Variant:
    body = ck.mapping(raw, keys)
    ck.known(body, ["id", "label", *VARIANT_STAGES], keys)
    for k in ("id", "label"):
        if k not in body:
            raise ck.fail(keys, f"missing key {k!r}")
        ck.typed(body[k], (str,), keys + (k,), "a string")
    if not _ID.match(body["id"]):
        raise ck.fail(keys + ("id",), f"expected lower-case letters, digits and '-', got {body['id']!r}")
    overrides = {s: _stage_params(ck, registry, s, body[s], keys + (s,)) for s in VARIANT_STAGES if s in body}
    if overrides.get("train", {}).get("method") == "monodepth2" and overrides.get("segment"):
        raise ck.fail(keys + ("segment",), "segment params have no effect with train method monodepth2 "
                      "(the baseline trains without motion masks)")
    return Variant(body["id"], body["label"], overrides)


def _budget_stages(ck: Checker, registry: Registry, raw: Any, keys: tuple[str, ...]) -> Overrides:
    body = ck.mapping(raw, keys)
    names = registry.names()
    out: Overrides = {}
    for stage, spec in body.items():
        if stage not in names:
            raise ck.fail(keys + (str(stage),), f"unknown stage (expected one of: {', '.join(names)})")
        inner = ck.mapping(spec, keys + (stage,))
        ck.known(inner, ["params"], keys + (stage,))
        out[stage] = _stage_params(ck, registry, stage, inner.get("params"), keys + (stage, "params"))
    return out


def parse_ablation(raw: Any, ck: Checker, registry: Registry, default_seed: int = 0) -> AblationSpec:
    """The ``ablation:`` mapping -> :class:`AblationSpec`; every problem a :class:`UserError`."""
    keys: tuple[str, ...] = ("ablation",)
    body = ck.mapping(raw, keys)
    ck.known(body, ["variants", "seeds", "report_variant", "budget_minutes", "threads", "estimate", "quick"], keys)
    raw_variants = body.get("variants")
    if not isinstance(raw_variants, list) or not raw_variants:
        raise ck.fail(keys + ("variants",), "expected a non-empty list of variants")
    variants = tuple(_variant(ck, registry, v, keys + ("variants", str(i))) for i, v in enumerate(raw_variants))
    seen: dict[str, int] = {}
    for i, v in enumerate(variants):
        if v.id in seen:
            raise ck.fail(keys + ("variants", str(i), "id"),
                          f"duplicate variant id {v.id!r} (also variant {seen[v.id]})")
        seen[v.id] = i
    if "estimate" not in body:
        raise ck.fail(keys, "missing key 'estimate' (measured seconds per step, for the time plan)")
    estimate = _estimate(ck, body["estimate"], keys + ("estimate",), None)
    seeds = _seeds(ck, body["seeds"], keys + ("seeds",)) if "seeds" in body else (default_seed,)
    minutes = _num(ck, body.get("budget_minutes", 60), keys + ("budget_minutes",), 0.1)
    full = Budget(seeds, minutes, estimate)
    report_variant = body.get("report_variant", variants[-1].id)
    ck.typed(report_variant, (str,), keys + ("report_variant",), "a variant id")
    if report_variant not in seen:
        raise ck.fail(keys + ("report_variant",), f"no variant {report_variant!r} (ids: {', '.join(seen)})")
    qk = keys + ("quick",)
    q = ck.mapping(body.get("quick"), qk)
    ck.known(q, ["seeds", "budget_minutes", "estimate", "stages"], qk)
    quick = Budget(_seeds(ck, q["seeds"], qk + ("seeds",)) if "seeds" in q else seeds,
                   _num(ck, q.get("budget_minutes", 5), qk + ("budget_minutes",), 0.1),
                   _estimate(ck, q["estimate"], qk + ("estimate",), estimate) if "estimate" in q else estimate,
                   _budget_stages(ck, registry, q.get("stages"), qk + ("stages",)))
    threads = body.get("threads")
    if threads is not None:
        ck.typed(threads, (int,), keys + ("threads",), "an integer >= 1")
        if threads < 1:
            raise ck.fail(keys + ("threads",), f"expected an integer >= 1, got {threads!r}")
    return AblationSpec(ck.path, variants, report_variant, full, quick, threads)


def load_ablation(path: str | Path, registry: Registry, default_seed: int = 0) -> AblationSpec:
    """Read ``path``'s ``ablation:`` section (the rest of the file is an ordinary manifest)."""
    path = Path(path).resolve()
    data, lines = load_yaml_with_lines(path)
    ck = Checker(path, lines)
    data = ck.mapping(data, ())
    if "ablation" not in data:
        raise ck.fail((), "no 'ablation:' section (jdof-pipe ablation needs the study's variants)")
    return parse_ablation(data["ablation"], ck, registry, default_seed)


def variant_stage_value(variant: Variant, base: Mapping[str, Mapping[str, Any]], stage: str, key: str,
                        default: Any) -> Any:
    """A param as this variant sees it: its override, else the manifest's value, else ``default``."""
    if key in variant.overrides.get(stage, {}):
        return variant.overrides[stage][key]
    return base.get(stage, {}).get(key, default)
