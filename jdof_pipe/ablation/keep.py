"""The cache entries a study owns, so that ``jdof-pipe cache gc`` keeps them.

A study's runs are manifests derived in memory (:mod:`.expand`), so a plain ``resolve`` of the base
manifest does not reach them: without this, ``cache gc -m`` on the manifest that holds the
``ablation:`` section would delete every variant's training run. Both budgets are kept (the full
study and its ``--quick`` smoke run); the trainer's refreshed masks are kept through the train
entries' ``produces``. The study's report entry is not: its key holds the ``--out`` path, and
``jdof-pipe ablation`` rebuilds it in seconds from the cached runs.
"""

from __future__ import annotations

from jdof_pipe.ablation.collect import EVAL_STAGES
from jdof_pipe.ablation.expand import expand
from jdof_pipe.ablation.spec import AblationSpec, load_ablation
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve


def has_study(manifest: Manifest) -> bool:
    """Whether the manifest file has an ``ablation:`` section."""
    return ("ablation",) in manifest.lines


def load_study(manifest: Manifest, registry: Registry) -> AblationSpec:
    """The manifest's ``ablation:`` section; its seeds default to the manifest's ``train.seed_offset``."""
    train_offset = manifest.stage_params.get("train", {}).get("seed_offset", 0)
    return load_ablation(manifest.path, registry, default_seed=train_offset)


def study_entries(manifest: Manifest, registry: Registry) -> set[tuple[str, str]]:
    """``(stage, key)`` of every entry the study resolves to (full and quick); empty without a study."""
    if not has_study(manifest):
        return set()
    spec = load_study(manifest, registry)
    keep: set[tuple[str, str]] = set()
    for quick in (False, True):
        _, runs = expand(manifest, spec, registry, quick)
        for r in runs:  # a run resolves the shared stages too (synth, shard, flow, export-gt: upstream)
            keep |= {(n.name, n.key) for n in resolve(r.manifest, registry, ["segment", *EVAL_STAGES]).values()}
    return keep
