"""Work checkpoints of a running ``train`` stage, and the ``kind: train`` checkpoint format.

A work checkpoint lives in ``<entry>/work/last.pt`` (written atomically: temp file, fsync,
rename), NOT in the part's staging folder, which the runner discards when a killed run retries.
It holds everything a bit-exact resume needs: the three networks, the three optimisers and
schedulers, every rank's RNG states, the reader position, the mask entry and the counters
(:class:`~jdof_pipe.train.state.TrainState`). The same payload is the stage's final
``checkpoint.pt``; ``config`` and ``models`` make ``jdof_pipe.checkpoint.load_flownet`` work on it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from jdof_pipe.checkpoint import config_to_dict, load_checkpoint, save_checkpoint
from jdof_pipe.errors import UserError
from jdof_pipe.models import JointNets
from jdof_pipe.train.config import TrainConfig
from jdof_pipe.train.ema import WeightAverage
from jdof_pipe.train.state import TrainState

WORK_NAME = "last.pt"


def _cpu(state: dict[str, Any]) -> dict[str, Any]:
    return {k: (v.detach().cpu() if isinstance(v, torch.Tensor) else v) for k, v in state.items()}


def _cpu_optim(state: dict[str, Any]) -> dict[str, Any]:
    return {"state": {k: _cpu(v) for k, v in state["state"].items()}, "param_groups": state["param_groups"]}


def train_payload(nets: JointNets, optims: dict, scheds: dict, state: TrainState,
                  rng_states: list[dict[str, Any]], cfg: TrainConfig,
                  ema: WeightAverage | None = None) -> dict[str, Any]:
    """The ``kind: train`` payload (tensors on the CPU). ``rng_states``: one per rank. With a
    weight average, ``ema`` holds its weights (a resume continues it)."""
    payload = {
        "config": config_to_dict(cfg.models),
        "method": cfg.method,
        "models": {n: _cpu(getattr(nets, n).state_dict()) for n in ("depth", "pose", "flow")},
        "optimizers": {n: _cpu_optim(o.state_dict()) for n, o in optims.items()},
        "schedulers": {n: s.state_dict() for n, s in scheds.items()},
        "rng": rng_states,
        "state": state.to_dict(),
    }
    if ema is not None:
        payload["ema"] = ema.state_dict()
    return payload


def final_payload(payload: dict[str, Any]) -> dict[str, Any]:
    """What ``checkpoint.pt`` holds: the payload with the averaged weights (if any) as ``models``,
    which every reader of a train checkpoint loads, and the raw ones as ``raw_models``."""
    if "ema" not in payload:
        return payload
    out = {k: v for k, v in payload.items() if k != "ema"}
    out["raw_models"], out["models"] = payload["models"], payload["ema"]
    return out


def save_work(work: Path, payload: dict[str, Any]) -> Path:
    """Replace ``work/last.pt`` atomically; returns its path."""
    path = work / WORK_NAME
    save_checkpoint(path, "train", payload)
    return path


def load_work(work: Path) -> dict[str, Any] | None:
    """The latest work checkpoint, or None when there is none."""
    path = work / WORK_NAME
    if not path.is_file():
        return None
    return load_checkpoint(path, kind="train")


def restore(payload: dict[str, Any], nets: JointNets, optims: dict, scheds: dict, where: Path,
            ema: WeightAverage | None = None) -> TrainState:
    """Load weights, optimiser and scheduler states (and the weight average) into the given
    objects; returns the state.

    A checkpoint the current code cannot load (another architecture) is a UserError naming it."""
    try:
        for n in ("depth", "pose", "flow"):
            getattr(nets, n).load_state_dict(payload["models"][n])
            optims[n].load_state_dict(payload["optimizers"][n])
            scheds[n].load_state_dict(payload["schedulers"][n])
        if ema is not None:
            ema.load_state_dict(payload["ema"])
        return TrainState.from_dict(payload["state"])
    except (KeyError, RuntimeError, ValueError, TypeError) as exc:
        raise UserError(f"{where}: cannot resume from this checkpoint ({type(exc).__name__}: "
                        f"{str(exc).splitlines()[0][:160]}); rerun with --force to start over") from None
