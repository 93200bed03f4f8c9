"""Manifests: YAML files that drive every stage (datasets, splits, cache root, per-stage params/resources)."""

from jdof_pipe.manifest.load import load_manifest
from jdof_pipe.manifest.model import DatasetSpec, Manifest

__all__ = ["DatasetSpec", "Manifest", "load_manifest"]
