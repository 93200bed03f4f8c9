"""Checkpoint files: atomic ``torch.save`` and safe loading (``weights_only=True``, never pickle).

Every checkpoint is a dict with ``kind`` (``"flownet"``, ``"train"``, ...) and ``format`` (an int
bumped on incompatible changes). A FlowNet checkpoint also holds the model config (as a plain dict)
and its ``state_dict``, so the ``flow`` stage can rebuild the net with no other input.
"""

from __future__ import annotations

import dataclasses
import io
import zipfile
from pathlib import Path
from typing import Any

import torch

from jdof_pipe.atomic import write_bytes
from jdof_pipe.errors import UserError

FORMAT = 2  # 2: FlowNet heads predict flow / FlowNet.OUTPUT_SCALE (format-1 FlowNets would misread)


def save_checkpoint(path: str | Path, kind: str, payload: dict[str, Any]) -> None:
    """Write ``{kind, format, **payload}`` to ``path`` atomically."""
    buf = io.BytesIO()
    torch.save({"kind": kind, "format": FORMAT, **payload}, buf)
    write_bytes(Path(path), buf.getvalue())


def load_checkpoint(path: str | Path, kind: str | None = None, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load with ``weights_only=True``; a missing, corrupt or wrong-kind file is a UserError naming it."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: checkpoint not found")
    _check_crc(path)
    try:
        obj = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many types for damaged files
        raise UserError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {str(exc)[:120]})") from None
    if not isinstance(obj, dict) or "kind" not in obj:
        raise UserError(f"{path}: not a jdof-pipe checkpoint (no 'kind')")
    if kind is not None and obj["kind"] != kind:
        raise UserError(f"{path}: a {obj['kind']!r} checkpoint, expected {kind!r}")
    if obj.get("format") != FORMAT:
        raise UserError(f"{path}: checkpoint format {obj.get('format')} (this version reads {FORMAT})")
    return obj


def _check_crc(path: Path) -> None:
    """torch.load does not check the zip's CRC-32s, so a flipped bit in a tensor loads silently as a
    wrong weight: check them first (a zlib pass over the file, ~1 GB/s)."""
    try:
        with zipfile.ZipFile(path) as zf:
            bad = zf.testzip()
    except Exception as exc:  # not a zip at all, or a damaged directory
        raise UserError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {str(exc)[:120]})") from None
    if bad is not None:
        raise UserError(f"{path}: corrupt checkpoint (CRC-32 mismatch in member {bad!r})")


def config_to_dict(config: Any) -> dict[str, Any]:
    """A ModelConfig as the plain dict ``ModelConfig.from_dict`` accepts (preset keys overridden)."""
    d = dataclasses.asdict(config)
    return {"preset": "paper", **{k: (dict(v, widths=list(v["widths"])) if isinstance(v, dict) else v)
                                  for k, v in d.items()}}


def save_flownet(path: str | Path, flownet: torch.nn.Module, config: Any, info: dict[str, Any] | None = None) -> None:
    """A FlowNet-only checkpoint (``kind: flownet``) that ``load_flownet`` rebuilds."""
    state = {k: v.detach().cpu() for k, v in flownet.state_dict().items()}
    save_checkpoint(path, "flownet", {"config": config_to_dict(config), "state_dict": state, "info": info or {}})


def save_nets(path: str | Path, nets: dict[str, torch.nn.Module], config: Any, info: dict[str, Any] | None = None) -> None:
    """A ``kind: train`` checkpoint of just the networks (``nets``: ``{"depth", "pose", "flow"}`` ->
    module; no optimiser, scheduler or RNG state, so it resumes nothing): ``config`` and ``models``
    laid out as the trainer's payload (:func:`jdof_pipe.train.checkpointing.train_payload`), which
    ``load_flownet``, ``jdof_pipe.predict.load_nets`` and ``load_depth_pose`` read."""
    models = {n: {k: v.detach().cpu() for k, v in net.state_dict().items()} for n, net in nets.items()}
    save_checkpoint(path, "train", {"config": config_to_dict(config), "models": models, "info": info or {}})


def load_flownet(path: str | Path, device: str | torch.device = "cpu") -> torch.nn.Module:
    """Rebuild the FlowNet of a ``flownet`` or ``train`` checkpoint; another architecture is a UserError."""
    from jdof_pipe.models import FlowNet, ModelConfig

    ck = load_checkpoint(path)
    if ck["kind"] == "train":
        config, state = ck["config"], ck["models"]["flow"]
    elif ck["kind"] == "flownet":
        config, state = ck["config"], ck["state_dict"]
    else:
        raise UserError(f"{path}: a {ck['kind']!r} checkpoint holds no FlowNet")
    cfg = ModelConfig.from_dict(config, where=f"{path}: config")
    net = FlowNet(cfg.flow.widths, cfg.num_scales)
    try:
        net.load_state_dict(state)
    except RuntimeError as exc:
        raise UserError(f"{path}: checkpoint from another architecture ({str(exc).splitlines()[0][:160]})") from None
    return net.to(device).eval()
