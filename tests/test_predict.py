"""``jdof-pipe predict``: images, folders and videos in; KITTI depth / flow PNGs, .npy and previews
out, equal to the predictors' own output whatever the batch size; bad inputs exit 2 naming them."""

from __future__ import annotations

from pathlib import Path

import click
import cv2
import numpy as np
import pytest
import torch
from click.testing import CliRunner

from jdof_pipe.checkpoint import save_flownet
from jdof_pipe.cli.common import Group
from jdof_pipe.cli.predict_cmd import predict
from jdof_pipe.data.kitti import read_depth_png, read_flow_png
from jdof_pipe.predict import DepthPredictor, FlowPredictor, load_nets
from tests.eval_world import save_train_checkpoint, tiny_config, tiny_nets

SIZE = (64, 32)  # working size (w, h)


@click.group(cls=Group)
def cli() -> None:
    """The project's CLI group (error handling), holding only ``predict``."""


cli.add_command(predict)


def _frames(n: int, h: int = 40, w: int = 72) -> list[np.ndarray]:
    """Textured frames that shift right by 2 px per frame."""
    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur(rng.integers(0, 255, (h, w + 2 * n, 3), dtype=np.uint8), (5, 5), 0)
    return [np.ascontiguousarray(base[:, 2 * (n - i):2 * (n - i) + w]) for i in range(n)]


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> dict:
    tmp = tmp_path_factory.mktemp("predict")
    ckpt = tmp / "checkpoint.pt"
    nets = tiny_nets(7)
    with torch.no_grad():  # the flow heads start near zero: make the flow large enough to tell pairs apart
        for head in nets.flow.heads:
            head.weight.mul_(200.0)
    save_train_checkpoint(ckpt, nets, input_size=list(SIZE))
    folder = tmp / "seq"
    folder.mkdir()
    frames = _frames(4)
    for i, f in enumerate(frames):
        cv2.imwrite(str(folder / f"f{i}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    return {"tmp": tmp, "ckpt": ckpt, "folder": folder, "frames": frames}


def _invoke(*args: str) -> object:
    return CliRunner().invoke(cli, ["predict", *args], catch_exceptions=False)


def test_folder_outputs_match_the_predictors(setup: dict) -> None:
    out1, out3 = setup["tmp"] / "o1", setup["tmp"] / "o3"
    for out, bs in ((out1, "1"), (out3, "3")):
        res = _invoke("--checkpoint", str(setup["ckpt"]), str(setup["folder"]), "--out", str(out),
                      "--batch-size", bs, "--device", "cpu")
        assert res.exit_code == 0, res.output
        assert "wrote 4 depth maps and 3 flows" in res.output and "64x32" in res.output
    nets = load_nets(setup["ckpt"])
    cpu = torch.device("cpu")
    depth = DepthPredictor(nets.depth, nets.config.min_depth, nets.config.max_depth, SIZE, cpu)
    flow = FlowPredictor(nets.flow, SIZE, cpu)
    frames = setup["frames"]
    disps = depth(frames)
    flows = flow(list(zip(frames[:-1], frames[1:])))
    assert min(np.abs(flows[i] - flows[i + 1]).mean() for i in range(2)) > 0.05  # pairs tell apart
    # the same files whatever the batch size (batch 3 splits the flow pairs across two windows);
    # batched convolutions may differ in the last float bits, hence the tolerances
    for out in (out1, out3):
        for i, f in enumerate(frames):
            d = np.load(out / "seq" / f"f{i}_depth.npy", allow_pickle=False)
            assert d.shape == f.shape[:2] and d.dtype == np.float32
            expect = 1.0 / cv2.resize(disps[i], (f.shape[1], f.shape[0]), interpolation=cv2.INTER_LINEAR)
            np.testing.assert_allclose(d, expect, rtol=1e-4)
            assert np.abs(read_depth_png(out / "seq" / f"f{i}_depth.png") - d).max() <= 0.5 / 256 + 1e-3
            assert (out / "seq" / f"f{i}_preview.png").is_file()
        for i in range(3):
            got, valid = read_flow_png(out / "seq" / f"f{i}_flow.png")
            assert valid.all() and np.abs(got - flows[i]).max() <= 0.5 / 64 + 1e-3
        assert not (out / "seq" / "f3_flow.png").exists()  # the last frame has no next frame


def test_video_and_loose_images(setup: dict) -> None:
    video = setup["tmp"] / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (72, 40))
    for f in _frames(5):
        writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    writer.release()
    out = setup["tmp"] / "ov"
    res = _invoke("--checkpoint", str(setup["ckpt"]), str(video), str(setup["folder"] / "f0.png"),
                  str(setup["folder"] / "f2.png"), "--out", str(out), "--batch-size", "2", "--device", "cpu")
    assert res.exit_code == 0, res.output
    assert "wrote 7 depth maps and 5 flows" in res.output  # video: 5 frames, 4 pairs; loose: 2 frames, 1 pair
    assert sorted(p.name for p in (out / "clip").glob("*_depth.png")) == [f"{i:06d}_depth.png" for i in range(5)]
    assert len(list((out / "clip").glob("*_flow.png"))) == 4
    assert (out / "f0_flow.png").is_file() and not (out / "f2_flow.png").exists()


def test_bad_inputs_exit_2_naming_them(setup: dict, tmp_path: Path) -> None:
    ck = str(setup["ckpt"])
    res = _invoke("--checkpoint", ck, str(tmp_path / "nope.png"), "--out", str(tmp_path / "o"))
    assert res.exit_code == 2 and "nope.png: input not found" in res.output
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    res = _invoke("--checkpoint", ck, str(text), "--out", str(tmp_path / "o"))
    assert res.exit_code == 2 and "notes.txt: not an image" in res.output
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png")
    res = _invoke("--checkpoint", ck, str(bad), "--out", str(tmp_path / "o"), "--device", "cpu")
    assert res.exit_code == 2 and "bad.png" in res.output and "corrupt" in res.output
    empty = tmp_path / "empty"
    empty.mkdir()
    res = _invoke("--checkpoint", ck, str(empty), "--out", str(tmp_path / "o"))
    assert res.exit_code == 2 and "empty: folder holds no image" in res.output
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"\x00" * 64)
    res = _invoke("--checkpoint", str(garbage), str(setup["folder"]), "--out", str(tmp_path / "o"))
    assert res.exit_code == 2 and "garbage.pt: not a readable checkpoint" in res.output
    flownet = tmp_path / "flownet.pt"
    save_flownet(flownet, tiny_nets(0).flow, tiny_config())
    res = _invoke("--checkpoint", str(flownet), str(setup["folder"]), "--out", str(tmp_path / "o"))
    assert res.exit_code == 2 and "expected 'train'" in res.output
    res = _invoke("--checkpoint", ck, str(setup["folder"]), "--out", str(tmp_path / "o"), "--width", "4",
                  "--height", "4", "--device", "cpu")
    assert res.exit_code == 2 and "too small" in res.output
    assert "Traceback" not in res.output
