"""The speed switches train, flow-pretrain and predict share: bf16 autocast on CUDA (``amp``, on by
default there, ignored on the CPU), the channels_last memory format (nets and frames; on both
devices: oneDNN's CPU convolutions are faster in it too) and ``torch.compile`` (opt-in: it compiles
on first use, minutes on a cold cache, and needs a C++ compiler on the CPU).
"""

from __future__ import annotations

import contextlib
from typing import Callable, ContextManager

import torch

Autocast = Callable[[], ContextManager]


def autocast_for(device: torch.device, amp: bool) -> Autocast:
    """A context factory: bf16 autocast on a CUDA device when ``amp``, else a no-op."""
    if amp and device.type == "cuda":
        return lambda: torch.autocast("cuda", dtype=torch.bfloat16)
    return contextlib.nullcontext


def prepare(module: torch.nn.Module, device: torch.device, channels_last: bool = True,
            compile: bool = False) -> torch.nn.Module:
    """``module`` on ``device`` (channels_last when asked) and, with ``compile``, compiled in place
    (``nn.Module.compile``: parameter names and checkpoints stay as they are)."""
    module.to(device)
    if channels_last:
        module.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    if compile:
        module.compile()
    return module


def frames_in(x: torch.Tensor, channels_last: bool) -> torch.Tensor:
    """A ``(B, C, H, W)`` batch in the nets' memory format."""
    return x.contiguous(memory_format=torch.channels_last) if channels_last else x
