"""Distributed data parallel from torchrun's environment: gloo on CPU, nccl on GPU. The one DDP
module of the project: train and flow-pretrain join the process group here (the device rule is
:mod:`jdof_pipe.device`).

Outside torchrun (``WORLD_SIZE`` unset or 1) everything here is a no-op. On a GPU the forward
runs under bf16 autocast; the networks and frames use channels_last on both devices (float32 on the CPU).
Each network is wrapped on its own (DepthNet, PoseNet and FlowNet are called once per step each,
which is what DDP's reducer expects).
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from datetime import timedelta
from typing import Any, ContextManager

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel

from jdof_pipe.device import resolve_device
from jdof_pipe.models import JointNets
from jdof_pipe.train.nets import TrainNets, plain


@dataclass(frozen=True)
class DistEnv:
    """This process's place: rank, world size, local rank, device; ``owns_group`` when this
    module initialised the process group (and so tears it down)."""

    rank: int
    world_size: int
    local_rank: int
    device: torch.device
    owns_group: bool = False
    amp: bool = False

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def channels_last(self) -> bool:
        """Nets and frames in channels_last: on GPU, and on the CPU too, where oneDNN's convolutions
        of the narrow demo nets run ~1.9x faster in that layout (DepthNet forward + backward on 16
        frames of 416x128, one thread: 1.76 s -> 0.92 s; a whole demo step 6.3 s -> 4.7 s)."""
        return self.device.type in ("cuda", "cpu")


def init_distributed(device_name: str, amp: bool = True, where: str = "stages.train.params.device") -> DistEnv:
    """Read RANK / WORLD_SIZE / LOCAL_RANK (torchrun) and join the process group if needed
    (``where`` names the device setting in errors)."""
    rank, world = int(os.environ.get("RANK", "0")), int(os.environ.get("WORLD_SIZE", "1"))
    local = int(os.environ.get("LOCAL_RANK", str(rank)))
    device = resolve_device(device_name, where, local)
    if device.type == "cuda":
        torch.cuda.set_device(device)
    owns = False
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo", init_method="env://",
                                rank=rank, world_size=world, timeout=timedelta(minutes=30))
        owns = True
    return DistEnv(rank, world, local, device, owns, amp=amp and device.type == "cuda")


def place(nets: JointNets, env: DistEnv) -> JointNets:
    """Move to the device (channels_last on GPU) — before optimisers are built or restored, so
    their state lives on the device too."""
    nets.to(env.device)
    if env.channels_last:
        nets.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    return nets


def wrap(nets: JointNets, env: DistEnv) -> TrainNets:
    """Wrap each (placed) network in DDP when distributed."""
    if not env.distributed:
        return plain(nets)
    ids = [env.device.index] if env.device.type == "cuda" else None
    ddp = {n: DistributedDataParallel(getattr(nets, n), device_ids=ids) for n in ("depth", "pose", "flow")}
    return TrainNets(ddp["depth"], ddp["pose"], ddp["flow"], nets)


def autocast(env: DistEnv) -> ContextManager:
    """bf16 autocast on GPU when enabled, else a no-op context."""
    if env.amp:
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return contextlib.nullcontext()


def barrier(env: DistEnv) -> None:
    if env.distributed:
        dist.barrier()


def gather_objects(env: DistEnv, obj: Any) -> list[Any]:
    """Every rank's ``obj``, in rank order (``[obj]`` in one process)."""
    if not env.distributed:
        return [obj]
    out: list[Any] = [None] * env.world_size
    dist.all_gather_object(out, obj)
    return out


def mean_over_ranks(env: DistEnv, values: dict[str, float]) -> dict[str, float]:
    """The mean of each value over the ranks (one all_reduce of a small vector)."""
    if not env.distributed:
        return dict(values)
    keys = sorted(values)
    vec = torch.tensor([values[k] for k in keys], dtype=torch.float64,
                       device=env.device if env.device.type == "cuda" else "cpu")
    dist.all_reduce(vec)
    return {k: float(v) / env.world_size for k, v in zip(keys, vec.tolist())}


def shutdown(env: DistEnv) -> None:
    """Leave the process group if this module joined it."""
    if env.owns_group and dist.is_initialized():
        dist.barrier()
        dist.destroy_process_group()
