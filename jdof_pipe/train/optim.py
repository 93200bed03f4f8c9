"""Three Adam optimisers (one per network) with step decay, as the paper trains (DESIGN §1 item 6)."""

from __future__ import annotations

from torch.optim import Adam
from torch.optim.lr_scheduler import StepLR

from jdof_pipe.models import JointNets
from jdof_pipe.train.config import TrainConfig

NETS = ("depth", "pose", "flow")


def build_optimizers(nets: JointNets, cfg: TrainConfig) -> tuple[dict[str, Adam], dict[str, StepLR]]:
    """``{net: Adam}`` at lr_depth / lr_pose / lr_flow and ``{net: StepLR}`` multiplying each lr
    by ``lr_gamma`` every ``lr_step_epochs`` epochs (stepped once per epoch)."""
    lrs = {"depth": cfg.lr_depth, "pose": cfg.lr_pose, "flow": cfg.lr_flow}
    optims = {n: Adam(getattr(nets, n).parameters(), lr=lrs[n]) for n in NETS}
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


def step_schedulers(scheds: dict[str, StepLR]) -> None:
    """End of an epoch."""
    for s in scheds.values():
        s.step()

