"""The torch device a stage runs on: ``auto`` (CUDA when available), ``cpu``, ``cuda`` or ``cuda:N``.

The one device rule of the project (train, flow-pretrain, flow, evaluation, predict). Under
torchrun, ``auto``/``cuda`` mean this process's GPU (``LOCAL_RANK``, modulo the visible GPUs).
"""

from __future__ import annotations

import re

import torch

from jdof_pipe.errors import UserError

_NAME = re.compile(r"auto|cpu|cuda(:[0-9]+)?")


def resolve_device(name: str, where: str = "device", local_rank: int = 0) -> torch.device:
    """``name`` -> a torch device; an unknown name or an absent GPU is a UserError naming ``where``.
    ``local_rank``: the GPU that ``auto``/``cuda`` pick (torchrun's ``LOCAL_RANK``)."""
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise UserError(f"{where}: expected auto, cpu, cuda or cuda:N, got {name!r}")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and torch.cuda.is_available():
        return torch.device("cuda", local_rank % torch.cuda.device_count())
    dev = torch.device(name)
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise UserError(f"{where}: {name} requested but CUDA is not available (use cpu or auto)")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise UserError(f"{where}: {name} requested but only {torch.cuda.device_count()} GPU(s) are visible")
    return dev
