"""Load and validate a manifest: unknown keys, wrong types and missing paths are :class:`UserError`s.

Every message has the form ``FILE:LINE: key.path: problem (expected ...)``. Top-level defaults are
defined here once; stage parameter defaults live in each stage declaration (``jdof_pipe.stage``).
Relative paths resolve against the manifest's folder; ``${VAR}`` expands from the environment.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable, Mapping

from jdof_pipe.manifest.checker import Checker, check_param
from jdof_pipe.manifest.model import DATASET_FORMATS, DatasetSpec, Manifest
from jdof_pipe.manifest.yamlpos import load_yaml_with_lines
from jdof_pipe.stage import Resources
from jdof_pipe.storage import is_url, local_path, mirror_dir, normalise_url, open_mirror

TOP_LEVEL: dict[str, tuple[tuple[type, ...], str]] = {
    "name": ((str,), "a string"),
    "cache_root": ((str,), "a path or an fsspec URL (s3://bucket/prefix)"),
    "seed": ((int,), "an integer"),
    "deterministic": ((bool,), "true or false"),
    "workers": ((int,), "an integer (local process-pool size)"),
    "datasets": ((dict,), "a mapping name -> {format, root}"),
    "splits": ((dict,), "a mapping name -> split file path"),
    "stages": ((dict,), "a mapping stage -> {params, resources}"),
    "ablation": ((dict,), "a mapping (the study that `jdof-pipe ablation` runs; checked there)"),
}
DEFAULT_CACHE_ROOT = ".jdof-cache"
SectionCheck = Callable[[Any, Checker, Any], Any]


def _stages(ck: Checker, raw: dict[str, Any], registry: Any) -> tuple[dict, dict]:
    params_out: dict[str, dict[str, Any]] = {}
    res_out: dict[str, dict[str, Any]] = {}
    names = registry.names()
    res_types = Resources.field_types()
    for name, body in raw.items():
        keys = ("stages", str(name))
        if name not in names:
            raise ck.fail(keys, f"unknown stage (expected one of: {', '.join(sorted(names))})")
        body = ck.mapping(body, keys)
        ck.known(body, ["params", "resources"], keys)
        stage = registry.get(name)
        params = ck.mapping(body.get("params"), keys + ("params",))
        ck.known(params, list(stage.params), keys + ("params",))
        for k, v in params.items():
            check_param(ck, stage.params[k], v, keys + ("params", k))
        resources = ck.mapping(body.get("resources"), keys + ("resources",))
        ck.known(resources, list(res_types), keys + ("resources",))
        for k, v in resources.items():
            if v is not None:
                ck.typed(v, res_types[k], keys + ("resources", k), res_types[k][0].__name__)
        params_out[name], res_out[name] = dict(params), dict(resources)
    return params_out, res_out


def _datasets(ck: Checker, data: Mapping[str, Any]) -> dict[str, DatasetSpec]:
    """``datasets:``: each a format and a root (a checked path, or an fsspec URL read via a mirror)."""
    datasets: dict[str, DatasetSpec] = {}
    for name, spec in ck.mapping(data.get("datasets"), ("datasets",)).items():
        keys = ("datasets", str(name))
        spec = ck.mapping(spec, keys)
        ck.known(spec, ["format", "root"], keys)
        fmt = spec.get("format")
        if fmt not in DATASET_FORMATS:
            raise ck.fail(keys + ("format",), f"expected one of {', '.join(DATASET_FORMATS)}, got {fmt!r}")
        root = None
        if fmt == "synth":
            if "root" in spec:
                raise ck.fail(keys + ("root",), "a synth dataset has no root (the synth stage builds it)")
        elif "root" not in spec:
            raise ck.fail(keys, f"missing key 'root' (a {fmt} dataset needs its folder)")
        else:
            ck.typed(spec["root"], (str,), keys + ("root",), "a path or an fsspec URL")
            text = ck.expand_text(spec["root"], keys + ("root",))
            if is_url(text):  # in object storage: the stages read a local mirror of it
                url = normalise_url(text)
                datasets[str(name)] = DatasetSpec(str(name), fmt, mirror_dir("datasets", url), url)
                continue
            root = ck.existing_path(spec["root"], keys + ("root",))
        datasets[str(name)] = DatasetSpec(str(name), fmt, root)
    return datasets


def _cache_root(ck: Checker, data: Mapping[str, Any], cache_root: str | Path | None) -> tuple[Path, str | None]:
    """``(local root, store URL or None)``: the flag, else ``$JDOF_CACHE``, else the manifest's
    ``cache_root``, else ``./.jdof-cache``; a URL's local root is its mirror."""
    if cache_root is None:
        cache_root = os.environ.get("JDOF_CACHE") or None
    if cache_root is not None:
        text = str(cache_root)
        if not is_url(text):
            return Path(local_path(text)).expanduser().resolve(), None
    elif "cache_root" in data:
        text = ck.expand_text(data["cache_root"], ("cache_root",))
        if not is_url(text):
            return ck.expand(data["cache_root"], ("cache_root",)), None
    else:
        return Path(DEFAULT_CACHE_ROOT).resolve(), None
    url = normalise_url(text)
    return open_mirror(url), url  # entries are worked on in the mirror; jdof_pipe.cache.remote syncs them


def load_manifest(path: str | Path, registry: Any, cache_root: str | Path | None = None,
                  sections: Mapping[str, SectionCheck] | None = None) -> Manifest:
    """Load, validate and resolve ``path``. ``cache_root`` (CLI flag) beats ``$JDOF_CACHE``, which
    beats the manifest's ``cache_root``, which beats ``./.jdof-cache``. ``sections``: checkers of
    top-level sections owned by a feature above this layer (``{"ablation": parse_ablation}``), called
    as ``check(value, checker, registry)`` when the manifest has that section."""
    path = Path(path).resolve()
    data, lines = load_yaml_with_lines(path)
    ck = Checker(path, lines)
    data = ck.mapping(data, ())
    ck.known(data, list(TOP_LEVEL), ())
    for k, v in data.items():
        ck.typed(v, TOP_LEVEL[k][0], (k,), TOP_LEVEL[k][1])
    if data.get("workers") is not None and data["workers"] < 1:
        raise ck.fail(("workers",), f"expected an integer >= 1 (local process-pool size), got {data['workers']!r}")

    datasets = _datasets(ck, data)

    splits = {
        str(n): ck.existing_path(p, ("splits", str(n)))
        for n, p in ck.mapping(data.get("splits"), ("splits",)).items()
    }
    stage_params, stage_res = _stages(ck, ck.mapping(data.get("stages"), ("stages",)), registry)
    for section, check in (sections or {}).items():  # e.g. the ablation study's, from the CLI
        if section in data:
            check(data[section], ck, registry)

    root, cache_url = _cache_root(ck, data, cache_root)

    deterministic = bool(data.get("deterministic", False)) or os.environ.get("JDOF_DETERMINISTIC") == "1"
    manifest = Manifest(
        path=path,
        name=str(data.get("name", path.stem)),
        seed=int(data.get("seed", 0)),
        deterministic=deterministic,
        cache_root=root,
        cache_url=cache_url,
        workers=data.get("workers"),
        datasets=datasets,
        splits=splits,
        stage_params=stage_params,
        stage_resources=stage_res,
        lines=lines,
    )
    for name in stage_params:
        stage = registry.get(name)
        if stage.validate is not None:
            stage.validate(resolve_params_raw(stage, stage_overrides(stage, stage_params)), manifest)
    return manifest


def stage_overrides(stage: Any, stage_params: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The manifest's values for ``stage``: its own section, on top of the section of the stage it
    takes its params from (``Stage.params_from``, e.g. ``train-baseline`` from ``train``: the same
    budget), less the keys it does not inherit (``Stage.not_inherited``)."""
    out: dict[str, Any] = {}
    source = getattr(stage, "params_from", None)
    if source:
        skip = set(getattr(stage, "not_inherited", ()))
        out.update({k: v for k, v in stage_params.get(source, {}).items() if k in stage.params and k not in skip})
    out.update(stage_params.get(stage.name, {}))
    return out


def resolve_params_raw(stage: Any, overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Stage defaults overridden by the manifest's values."""
    out = stage.defaults()
    out.update(overrides)
    return out
