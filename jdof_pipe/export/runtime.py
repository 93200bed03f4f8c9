"""Run an export folder (``jdof-pipe export``'s output) with the predictors' interface, so that
``jdof-pipe predict --checkpoint DIR`` writes the same files as with a torch checkpoint: ONNX through
onnxruntime (CPU), TorchScript through ``torch.jit.load``. Pre- and post-processing are the torch
predictors' own (:func:`frames_to_tensor`, ``resize_flow``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from jdof_pipe.errors import UserError
from jdof_pipe.export.write import read_model_json
from jdof_pipe.geometry.flow import resize_flow
from jdof_pipe.predict.depth import frames_to_tensor

Run = Callable[..., np.ndarray]


def _runner(folder: Path, info: dict[str, Any], name: str) -> Run:
    """``run(*arrays) -> output`` for the graph ``name`` (``depthnet`` / ``flownet``)."""
    path = folder / info[name]["file"]
    if not path.is_file():
        raise UserError(f"{path}: missing from the export folder")
    if info["format"] == "onnx":
        try:
            import onnxruntime as ort
        except ImportError:
            raise UserError("an ONNX export folder needs onnxruntime: pip install 'jdof-pipe[onnx]'") from None
        try:
            session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime's load errors have no common type
            raise UserError(f"{path}: cannot load the ONNX model ({str(exc).splitlines()[0][:160]})") from None
        names = [i.name for i in session.get_inputs()]
        return lambda *xs: session.run(None, dict(zip(names, xs)))[0]
    try:
        module = torch.jit.load(str(path), map_location="cpu").eval()
    except (RuntimeError, ValueError) as exc:
        raise UserError(f"{path}: cannot load the TorchScript model ({str(exc).splitlines()[0][:160]})") from None

    def run(*xs: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return module(*[torch.from_numpy(x) for x in xs]).numpy()

    return run


class ExportedDepth:
    """``predictor(images) -> [(h, w) float32 scaled disparity]`` at the export's working size."""

    def __init__(self, folder: Path, info: dict[str, Any]) -> None:
        self.size = (int(info["input_size"][0]), int(info["input_size"][1]))
        self.run = _runner(folder, info, "depthnet")

    def __call__(self, images: Sequence[np.ndarray]) -> list[np.ndarray]:
        if not images:
            return []
        x = frames_to_tensor(images, self.size, torch.device("cpu")).numpy()
        return list(self.run(x)[:, 0].astype(np.float32))


class ExportedFlow:
    """``predictor([(frame_t, frame_t1), ...]) -> [(H, W, 2) float32]`` at each pair's resolution."""

    def __init__(self, folder: Path, info: dict[str, Any]) -> None:
        self.size = (int(info["input_size"][0]), int(info["input_size"][1]))
        self.run = _runner(folder, info, "flownet")

    def __call__(self, pairs: Sequence[tuple[np.ndarray, np.ndarray]]) -> list[np.ndarray]:
        if not pairs:
            return []
        cpu = torch.device("cpu")
        a = frames_to_tensor([p[0] for p in pairs], self.size, cpu).numpy()
        b = frames_to_tensor([p[1] for p in pairs], self.size, cpu).numpy()
        flow = torch.from_numpy(self.run(a, b))
        out = []
        for i, (fa, _) in enumerate(pairs):
            full = resize_flow(flow[i:i + 1].float(), (fa.shape[0], fa.shape[1]))
            out.append(np.ascontiguousarray(full[0].permute(1, 2, 0).numpy()))
        return out


def load_exported(folder: Path) -> tuple[ExportedDepth, ExportedFlow, dict[str, Any]]:
    info = read_model_json(folder)
    return ExportedDepth(folder, info), ExportedFlow(folder, info), info
