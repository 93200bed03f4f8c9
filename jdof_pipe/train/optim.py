"""Three Adam optimisers (one per network) with step decay, as the paper trains (DESIGN §1 item 6),
or a half-cosine decay to 0 over the run (``lr_schedule: cosine``); both stepped once per epoch."""

from __future__ import annotations

import math

from torch.optim import Adam
from torch.optim.lr_scheduler import LambdaLR, LRScheduler, StepLR

from jdof_pipe.models import JointNets
from jdof_pipe.train.config import TrainConfig

NETS = ("depth", "pose", "flow")


def cosine_factor(epoch: int, epochs: int) -> float:
    """The lr multiplier at the start of ``epoch`` of ``epochs``: ``(1 + cos(pi e / E)) / 2``."""
    return 0.5 * (1.0 + math.cos(math.pi * min(epoch, epochs) / max(1, epochs)))


def build_optimizers(nets: JointNets, cfg: TrainConfig) -> tuple[dict[str, Adam], dict[str, LRScheduler]]:
    """``{net: Adam}`` at lr_depth / lr_pose / lr_flow and one scheduler each (stepped once per
    epoch): ``step`` multiplies each lr by ``lr_gamma`` every ``lr_step_epochs`` epochs; ``cosine``
    by :func:`cosine_factor`."""
    lrs = {"depth": cfg.lr_depth, "pose": cfg.lr_pose, "flow": cfg.lr_flow}
    optims = {n: Adam(getattr(nets, n).parameters(), lr=lrs[n]) for n in NETS}
    scheds: dict[str, LRScheduler]
    if cfg.lr_schedule == "cosine":
        scheds = {n: LambdaLR(optims[n], lambda e: cosine_factor(e, cfg.epochs)) for n in NETS}
    else:
        scheds = {n: StepLR(optims[n], step_size=max(1, cfg.lr_step_epochs), gamma=cfg.lr_gamma) for n in NETS}
    return optims, scheds


def learning_rates(optims: dict[str, Adam]) -> dict[str, float]:
    """The current lr of each optimiser, keyed ``lr_<net>``."""
    return {f"lr_{n}": float(o.param_groups[0]["lr"]) for n, o in optims.items()}


def zero_grad(optims: dict[str, Adam]) -> None:
    for o in optims.values():
        o.zero_grad(set_to_none=True)


def step_all(optims: dict[str, Adam]) -> None:
    for o in optims.values():
        o.step()


def step_schedulers(scheds: dict[str, LRScheduler]) -> None:
    """End of an epoch."""
    for s in scheds.values():
        s.step()

