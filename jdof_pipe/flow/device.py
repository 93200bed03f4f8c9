"""The torch device a stage runs on: ``auto`` (CUDA when available), ``cpu``, ``cuda`` or ``cuda:N``."""

from __future__ import annotations

import re

import torch

from jdof_pipe.errors import UserError

_NAME = re.compile(r"auto|cpu|cuda(:[0-9]+)?")


def resolve_device(name: str, where: str = "device") -> torch.device:
    """``name`` -> a torch device; an unknown name or an absent GPU is a UserError naming ``where``."""
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise UserError(f"{where}: expected auto, cpu, cuda or cuda:N, got {name!r}")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(name)
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise UserError(f"{where}: {name} requested but CUDA is not available (use cpu or auto)")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise UserError(f"{where}: {name} requested but only {torch.cuda.device_count()} GPU(s) are visible")
    return dev
