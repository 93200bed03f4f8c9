"""``jdof-pipe export``: ONNX (onnxruntime) and TorchScript graphs equal the torch predictors within
1e-4 relative, on real KITTI frames and on any batch size; ``predict --checkpoint DIR`` writes the
same files as with the torch checkpoint; a folder that is no export is one line, exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from jdof_pipe.cli.main import cli
from jdof_pipe.data.frames import read_rgb
from jdof_pipe.export.runtime import load_exported
from jdof_pipe.predict import DepthPredictor, FlowPredictor, load_nets
from tests.eval_world import save_train_checkpoint, tiny_nets

pytest.importorskip("onnxruntime", reason="the onnx extra is not installed (pip install 'jdof-pipe[onnx]')")

SIZE = (96, 32)
DRIVE = "kitti_raw/2011_09_26/2011_09_26_drive_0013_sync/image_02/data"


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-12))


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict:
    tmp = tmp_path_factory.mktemp("export")
    nets = tiny_nets(5)
    with torch.no_grad():  # flow heads start near zero: make the flow large enough to compare
        for head in nets.flow.heads:
            head.weight.mul_(100.0)
    ckpt = tmp / "checkpoint.pt"
    save_train_checkpoint(ckpt, nets, input_size=list(SIZE))
    runner = CliRunner()
    for fmt in ("onnx", "torchscript"):
        res = runner.invoke(cli, ["export", "--checkpoint", str(ckpt), "--format", fmt, "--out", str(tmp / fmt)])
        assert res.exit_code == 0, res.output
    loaded = load_nets(ckpt, "cpu")
    cpu = torch.device("cpu")
    torch_depth = DepthPredictor(loaded.depth, loaded.config.min_depth, loaded.config.max_depth, SIZE, cpu)
    return {"tmp": tmp, "ckpt": ckpt, "depth": torch_depth, "flow": FlowPredictor(loaded.flow, SIZE, cpu)}


def _frames(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(3)
    return [rng.integers(0, 255, (40, 120, 3), dtype=np.uint8) for _ in range(n)]


@pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
def test_model_json_and_parity_on_any_batch(exported: dict, fmt: str) -> None:
    folder = exported["tmp"] / fmt
    info = json.loads((folder / "model.json").read_text())
    assert info["format"] == fmt and info["input_size"] == list(SIZE) and info["depth_range"] == [0.1, 100.0]
    assert (info["opset"] == 18) == (fmt == "onnx") and (folder / info["depthnet"]["file"]).is_file()
    depth, flow, _ = load_exported(folder)
    for n in (1, 3):  # the batch axis is dynamic
        frames = _frames(n + 1)
        for got, ref in zip(depth(frames[:n]), exported["depth"](frames[:n])):
            assert got.shape == ref.shape == (SIZE[1], SIZE[0]) and _rel(got, ref) < 1e-4
        pairs = list(zip(frames[:n], frames[1:]))
        for got, ref in zip(flow(pairs), exported["flow"](pairs)):
            assert got.shape == ref.shape == (40, 120, 2) and _rel(got, ref) < 1e-4


@pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
def test_parity_on_real_kitti_frames(exported: dict, fmt: str, real_data: Path) -> None:
    frames = [read_rgb(p) for p in sorted((real_data / DRIVE).glob("*.png"))[:3]]
    depth, flow, _ = load_exported(exported["tmp"] / fmt)
    for got, ref in zip(depth(frames), exported["depth"](frames)):
        assert _rel(got, ref) < 1e-4
    pairs = list(zip(frames[:-1], frames[1:]))
    for got, ref in zip(flow(pairs), exported["flow"](pairs)):
        assert got.shape == frames[0].shape[:2] + (2,) and _rel(got, ref) < 1e-4


def test_predict_with_an_export_folder_writes_the_same_files(exported: dict, tmp_path: Path) -> None:
    import cv2

    seq = tmp_path / "seq"
    seq.mkdir()
    for i, f in enumerate(_frames(3)):
        cv2.imwrite(str(seq / f"f{i}.png"), f)
    runner = CliRunner()
    outs = {}
    for name, ckpt in (("torch", exported["ckpt"]), ("onnx", exported["tmp"] / "onnx")):
        res = runner.invoke(cli, ["predict", "--checkpoint", str(ckpt), str(seq), "--out", str(tmp_path / name)])
        assert res.exit_code == 0, res.output
        outs[name] = tmp_path / name
    files = {n: sorted(p.relative_to(o).as_posix() for p in o.rglob("*") if p.is_file()) for n, o in outs.items()}
    assert files["torch"] == files["onnx"] and any(f.endswith(".npy") for f in files["torch"])
    for rel in (f for f in files["torch"] if f.endswith(".npy")):
        assert _rel(np.load(outs["onnx"] / rel, allow_pickle=False), np.load(outs["torch"] / rel, allow_pickle=False)) < 1e-4


def test_not_an_export_folder_is_one_line(tmp_path: Path) -> None:
    img = tmp_path / "a.png"
    import cv2

    cv2.imwrite(str(img), np.zeros((32, 96, 3), np.uint8))
    res = CliRunner().invoke(cli, ["predict", "--checkpoint", str(tmp_path), str(img), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "not an export folder (no model.json" in res.output
