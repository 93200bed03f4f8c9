"""``jdof-pipe export``: a train checkpoint's DepthNet and FlowNet as ONNX (opset :data:`OPSET`,
torch's ``torch.export``-based exporter) or TorchScript (traced), plus ``model.json``::

    depthnet.onnx | depthnet.pt      image -> disparity      (jdof_pipe.export.graphs)
    flownet.onnx  | flownet.pt       frame_t, frame_t1 -> flow
    model.json                       format, opset, input size (w, h), input layout and range,
                                     normalisation (inside the graphs), depth range, the
                                     checkpoint's sha256

Each file is written atomically. The exporters need the ``onnx`` extra (``pip install
jdof-pipe[onnx]``) for ONNX; TorchScript needs only torch.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import torch

from jdof_pipe.atomic import write_json
from jdof_pipe.cache.keys import sha256_file
from jdof_pipe.errors import UserError
from jdof_pipe.export.graphs import DepthGraph, FlowGraph
from jdof_pipe.predict.load import load_nets

OPSET = 18
FORMATS = ("onnx", "torchscript")


def _atomic(path: Path, write: Any) -> None:
    """``write(tmp_path)`` then rename onto ``path`` (a reader never sees half a model)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)


def _onnx(graph: torch.nn.Module, args: tuple, names: list[str], output: str, path: Path) -> None:
    try:
        import onnx  # noqa: F401  (the exporter's dependency; a clear error when it is missing)
        import onnxscript  # noqa: F401
    except ImportError as exc:
        raise UserError(f"export --format onnx needs the onnx extra: pip install 'jdof-pipe[onnx]' ({exc.name} "
                        "is missing)") from None
    batch = torch.export.Dim("batch", min=1, max=4096)
    shapes = {n: {0: batch} for n in names}

    def write(tmp: Path) -> None:
        torch.onnx.export(graph, args, str(tmp), input_names=names, output_names=[output], dynamic_shapes=shapes,
                          opset_version=OPSET, dynamo=True, external_data=False, verbose=False)

    _atomic(path, write)


def _torchscript(graph: torch.nn.Module, args: tuple, path: Path) -> None:
    with torch.no_grad():
        traced = torch.jit.trace(graph, args, check_trace=False)
    _atomic(path, lambda tmp: traced.save(str(tmp)))


def export_checkpoint(checkpoint: Path, out: Path, fmt: str = "onnx",
                      size: tuple[int, int] | None = None) -> dict[str, Any]:
    """Write the two graphs and ``model.json`` to ``out``; returns what ``model.json`` holds."""
    if fmt not in FORMATS:
        raise UserError(f"export: --format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    nets = load_nets(checkpoint, "cpu")
    w, h = size or nets.input_size or (416, 128)
    out.mkdir(parents=True, exist_ok=True)
    depth = DepthGraph(nets.depth, nets.config.min_depth, nets.config.max_depth).eval()
    flow = FlowGraph(nets.flow).eval()
    x, x1 = torch.rand(2, 3, h, w), torch.rand(2, 3, h, w)  # two tensors: one passed twice traces as one input
    ext = "onnx" if fmt == "onnx" else "pt"
    if fmt == "onnx":
        _onnx(depth, (x,), ["image"], "disparity", out / f"depthnet.{ext}")
        _onnx(flow, (x, x1), ["frame_t", "frame_t1"], "flow", out / f"flownet.{ext}")
    else:
        _torchscript(depth, (x,), out / f"depthnet.{ext}")
        _torchscript(flow, (x, x1), out / f"flownet.{ext}")
    info = {"format": fmt, "opset": OPSET if fmt == "onnx" else None, "input_size": [w, h],
            "input": "RGB float32 (B, 3, H, W) in [0, 1] at input_size; B is dynamic",
            "normalisation": "inside the graphs: (x - 0.45) / 0.225 per channel",
            "depthnet": {"file": f"depthnet.{ext}", "inputs": ["image"], "output": "disparity (B, 1, H, W)",
                         "depth": "1 / disparity, in depth_range (monocular: up to scale)"},
            "flownet": {"file": f"flownet.{ext}", "inputs": ["frame_t", "frame_t1"],
                        "output": "flow (B, 2, H, W), t -> t+1 in pixels of input_size, channel 0 = u"},
            "depth_range": [nets.config.min_depth, nets.config.max_depth],
            "checkpoint_sha256": sha256_file(checkpoint)}
    write_json(out / "model.json", info)
    return info


def read_model_json(folder: Path) -> dict[str, Any]:
    """An export folder's ``model.json``; a UserError naming it when missing or damaged."""
    path = folder / "model.json"
    try:
        info = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"{folder}: not an export folder (no model.json; make one with `jdof-pipe export`)") from None
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: unreadable ({type(exc).__name__})") from None
    if not isinstance(info, dict) or info.get("format") not in FORMATS or "input_size" not in info:
        raise UserError(f"{path}: not a jdof-pipe export description")
    return info
