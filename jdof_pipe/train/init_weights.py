"""``init_checkpoint`` / ``flownet_init``: start a fresh training run from stored network weights.

E.g. Cityscapes pretraining -> KITTI fine-tuning (the paper's "K+CS" row). The file is a ``kind:
train`` checkpoint (a ``train`` entry's ``checkpoint.pt``, or a ``work/last.pt``); only the three
networks' weights are taken, never the optimisers, schedulers, RNG or counters. The path may hold
``${VAR}`` and is relative to the manifest's folder; the file's sha256 enters the cache key (the
stage's ``key_extra``), not its path. Importing this module does not import torch (the key is
computed whenever a manifest is resolved).

``flownet_init: pretrain`` starts only the FlowNet from the ``flow-pretrain`` stage's checkpoint
(an input entry, so its key is in the train entry's key): e.g. a FlowNet distilled from DIS, so
that the FlowNet's L_flow target (the synthesised flow, which grows as depth and pose learn) does
not start far above what a near-zero FlowNet can follow in a short run.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import TYPE_CHECKING

from jdof_pipe.cache.keys import sha256_file
from jdof_pipe.errors import UserError

if TYPE_CHECKING:  # pragma: no cover
    from jdof_pipe.manifest.model import Manifest
    from jdof_pipe.models import JointNets

PARAM = "init_checkpoint"
NETS = ("depth", "pose", "flow")
FLOWNET_INITS = ("random", "pretrain")


def init_path(value: str, manifest: Manifest) -> Path:
    """The param's file: ``${VAR}`` expanded, relative paths against the manifest's folder; a
    missing variable or file is a UserError naming the manifest key."""
    where = manifest.where("stages", "train", "params", PARAM)

    def sub(m: re.Match[str]) -> str:
        if m.group(1) not in os.environ:
            raise UserError(f"{where}: environment variable ${{{m.group(1)}}} is not set")
        return os.environ[m.group(1)]

    p = Path(re.sub(r"\$\{(\w+)\}", sub, value)).expanduser()
    p = p if p.is_absolute() else (manifest.path.parent / p).resolve()
    if not p.is_file():
        raise UserError(f"{where}: {PARAM} not found: {p}")
    return p


def load_init_weights(nets: JointNets, path: Path, expect_sha256: str | None = None) -> None:
    """Copy the depth, pose and flow weights of the ``kind: train`` checkpoint ``path`` into ``nets``
    (in place, on their device). Missing, corrupt (CRC), wrong-kind or mis-shaped files, and a file
    whose bytes changed since the entry's key was computed (``expect_sha256``), are UserErrors."""
    from jdof_pipe.checkpoint import load_checkpoint

    if expect_sha256 is not None and sha256_file(path) != expect_sha256:
        raise UserError(f"{path}: {PARAM} changed since this run's cache key was computed; run again")
    ck = load_checkpoint(path, kind="train")
    models = ck.get("models")
    if not isinstance(models, dict) or any(not isinstance(models.get(n), dict) for n in NETS):
        raise UserError(f"{path}: {PARAM} holds no depth/pose/flow weights")
    for n in NETS:
        try:
            getattr(nets, n).load_state_dict(models[n])
        except RuntimeError as exc:
            raise UserError(f"{path}: {PARAM} {n} weights do not fit stages.train.params.models "
                            f"({_mismatch(exc)})") from None


def _mismatch(exc: RuntimeError) -> str:
    """The telling line of a ``load_state_dict`` error (its first size mismatch or missing key)."""
    lines = [x.strip() for x in str(exc).splitlines() if x.strip()]
    return (lines[1] if len(lines) > 1 else lines[0] if lines else type(exc).__name__)[:240]


def load_init_flownet(nets: JointNets, path: Path) -> None:
    """Copy the FlowNet of the ``kind: flownet`` (or ``train``) checkpoint ``path`` into ``nets.flow``;
    a FlowNet of other widths than ``stages.train.params.models`` is a UserError naming both."""
    from jdof_pipe.checkpoint import load_flownet

    net = load_flownet(path)
    try:
        nets.flow.load_state_dict(net.state_dict())
    except RuntimeError as exc:
        raise UserError(f"{path}: flownet_init: pretrain: the flow-pretrain FlowNet does not fit "
                        f"stages.train.params.models (make both stages' models the same; {_mismatch(exc)})") from None
