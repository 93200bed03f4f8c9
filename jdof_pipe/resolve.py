"""Resolve a manifest into the stage DAG: each stage's params, inputs and cache key.

A stage's key depends on its inputs' keys, so stages resolve in topological order. The DAG holds
the stages the manifest lists under ``stages:`` plus everything they need upstream.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from jdof_pipe.cache.entry import Entry
from jdof_pipe.cache.mirror import pull_state
from jdof_pipe.cache.keys import cache_key
from jdof_pipe.errors import UserError
from jdof_pipe.manifest.load import resolve_params_raw, stage_overrides
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.registry import Registry
from jdof_pipe.stage import Resources, Stage


@dataclass
class Node:
    """A resolved stage: what to run and where its entry lives."""

    stage: Stage
    params: dict[str, Any]
    inputs: dict[str, str]  # role -> upstream stage name
    input_keys: dict[str, str]  # role -> upstream key
    extra: dict[str, Any]
    key: str
    entry: Entry
    resources: Resources

    @property
    def name(self) -> str:
        return self.stage.name


def resolve_params(stage: Stage, manifest: Manifest) -> dict[str, Any]:
    return resolve_params_raw(stage, stage_overrides(stage, manifest.stage_params))


def resolve_resources(stage: Stage, manifest: Manifest) -> Resources:
    given = {k: v for k, v in manifest.stage_resources.get(stage.name, {}).items() if v is not None}
    base = stage.resources
    return Resources(**{**base.__dict__, **given})


def key_extra(stage: Stage, params: dict[str, Any], manifest: Manifest) -> dict[str, Any]:
    """What besides params and inputs enters ``stage``'s key: its own ``key_extra`` and, for a
    ``seeded`` stage, the manifest seed."""
    extra = stage.key_extra(params, manifest) if stage.key_extra else {}
    return {**extra, "seed": manifest.seed} if stage.seeded else extra


def resolve(manifest: Manifest, registry: Registry, targets: list[str] | None = None) -> dict[str, Node]:
    """``{stage name: Node}`` in topological order for ``targets`` (default: the manifest's stages)."""
    wanted = list(targets) if targets else manifest.stages
    nodes: dict[str, Node] = {}
    visiting: list[str] = []

    def visit(name: str) -> Node:
        if name in nodes:
            return nodes[name]
        if name in visiting:
            raise UserError(f"{manifest.path}: stage cycle: {' -> '.join(visiting + [name])}")
        try:
            stage = registry.get(name)
        except KeyError:
            raise UserError(f"unknown stage {name!r} (known: {', '.join(registry.names())})") from None
        visiting.append(name)
        params = resolve_params(stage, manifest)
        inputs = stage.input_roles(params, manifest)
        input_keys = {role: visit(up).key for role, up in inputs.items()}
        extra = key_extra(stage, params, manifest)
        key = cache_key(stage.name, stage.version, stage.keyed_params(params), input_keys, extra)
        visiting.pop()
        node = Node(stage, params, inputs, input_keys, extra, key, Entry(manifest.cache_root, name, key),
                    resolve_resources(stage, manifest))
        nodes[name] = node
        return node

    for name in wanted:
        visit(name)
    if manifest.cache_url is not None:  # a remote cache: what its store holds, in the local mirror
        for node in nodes.values():
            pull_state(node.entry)
    return nodes


def derived_node(manifest: Manifest, registry: Registry, name: str, overrides: dict[str, Any],
                 inputs: dict[str, Entry]) -> Node:
    """A node for stage ``name`` with ``overrides`` on top of the manifest's params and explicit
    input entries — how a running stage (the trainer's mask refresh) makes ordinary cache entries."""
    stage = registry.get(name)
    params = {**resolve_params(stage, manifest), **overrides}
    unknown = set(overrides) - set(stage.params)
    if unknown:
        raise KeyError(f"stage {name} has no params {sorted(unknown)}")
    roles = {role: e.stage for role, e in inputs.items()}
    input_keys = {role: e.key for role, e in inputs.items()}
    extra = key_extra(stage, params, manifest)
    key = cache_key(stage.name, stage.version, stage.keyed_params(params), input_keys, extra)
    return Node(stage, params, roles, input_keys, extra, key, Entry(manifest.cache_root, name, key),
                resolve_resources(stage, manifest))
