"""Cityscapes: camera json, hood crop with K, snippet triplets (synthetic tree) and the real frames."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from jdof_pipe.data.calib import scale_intrinsics
from jdof_pipe.data.cityscapes import (
    crop_hood,
    enumerate_cityscapes_triplets,
    list_sequence_frames,
    png_size,
    read_camera_json,
)
from jdof_pipe.errors import UserError

CAMERA = {"extrinsic": {"baseline": 0.209313, "pitch": 0.038, "roll": 0.0, "x": 1.7, "y": 0.1,
                        "yaw": -0.0195, "z": 1.22},
          "intrinsic": {"fx": 2262.52, "fy": 2265.3017905988554, "u0": 1096.98, "v0": 513.137}}


def _frame(root: Path, city: str, seq: int, frame: int, size: tuple[int, int] = (256, 128)) -> None:
    d = root / "leftImg8bit_sequence/train" / city
    d.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(d / f"{city}_{seq:06d}_{frame:06d}_leftImg8bit.png"), np.zeros((size[1], size[0], 3), np.uint8))


def _camera(root: Path, city: str, seq: int, frame: int, fx: float = 2262.52) -> None:
    d = root / "camera/train" / city
    d.mkdir(parents=True, exist_ok=True)
    cam = json.loads(json.dumps(CAMERA))
    cam["intrinsic"]["fx"] = fx
    (d / f"{city}_{seq:06d}_{frame:06d}_camera.json").write_text(json.dumps(cam))


def test_read_camera_json(tmp_path: Path) -> None:
    _camera(tmp_path, "aachen", 0, 19)
    K = read_camera_json(tmp_path / "camera/train/aachen/aachen_000000_000019_camera.json")
    np.testing.assert_array_equal(K, [[2262.52, 0, 1096.98], [0, 2265.3017905988554, 513.137], [0, 0, 1]])
    (tmp_path / "bad_camera.json").write_text('{"intrinsic": {"fx": 1}}')
    with pytest.raises(UserError, match="bad_camera.json"):
        read_camera_json(tmp_path / "bad_camera.json")


def test_crop_hood_keeps_top_and_K_then_scales() -> None:
    image = np.arange(100 * 40 * 3, dtype=np.uint16).reshape(100, 40, 3)
    K = np.array([[50.0, 0, 20.0], [0, 48.0, 45.0], [0, 0, 1]])
    cropped, K_crop = crop_hood(image, K)
    assert cropped.shape == (75, 40, 3)
    np.testing.assert_array_equal(cropped, image[:75])
    np.testing.assert_array_equal(K_crop, K)
    # a pixel keeps its row after a bottom crop: the projection of a point is unchanged
    K_work = scale_intrinsics(K_crop, (40, 75), (20, 15))
    np.testing.assert_allclose(K_work, [[25, 0, 9.75], [0, 9.6, 8.6], [0, 0, 1]])
    with pytest.raises(UserError, match="fraction"):
        crop_hood(image, K, fraction=1.0)


def test_snippet_triplets_with_stride_and_camera_fallback(tmp_path: Path) -> None:
    for f in list(range(10, 15)) + [100, 101, 102]:
        _frame(tmp_path, "bad-honnef", 0, f)
    for f in (5, 6, 7):
        _frame(tmp_path, "bad-honnef", 1, f)
    _camera(tmp_path, "bad-honnef", 0, 12, fx=2000.0)
    _camera(tmp_path, "bad-honnef", 0, 101, fx=2100.0)
    _camera(tmp_path, "bad-honnef", 1, 19)  # not a sequence frame: the fallback for seq 1
    triplets, skipped = enumerate_cityscapes_triplets(tmp_path, "train", 128, 48)
    assert [t.key for t in triplets] == ["bad-honnef_000000_000011", "bad-honnef_000000_000012",
                                         "bad-honnef_000000_000013", "bad-honnef_000000_000101",
                                         "bad-honnef_000001_000006"]
    assert len(skipped) == 6
    t11, t12 = triplets[0], triplets[1]
    assert Path(t11.prev).name == "bad-honnef_000000_000010_leftImg8bit.png"
    assert (t11.orig_size, t11.crop_box, t11.size, t11.drive) == ((256, 128), (0, 0, 256, 96), (128, 48),
                                                                  "bad-honnef_000000")
    # json K is for 2048x1024; images are 256x128 (1/8), crop to 256x96, then to 128x48 (1/2)
    fx = 2000.0 / 16
    cx = (1096.98 + 0.5) / 16 - 0.5
    cy = (513.137 + 0.5) / 16 - 0.5
    np.testing.assert_allclose(t12.K_array(), [[fx, 0, cx], [0, 2265.3017905988554 / 16, cy], [0, 0, 1]])
    np.testing.assert_allclose(t11.K_array(), t12.K_array())  # frame 11 has no json: same-seq fallback
    assert triplets[3].K_array()[0, 0] == pytest.approx(2100.0 / 16)

    stride2, skipped2 = enumerate_cityscapes_triplets(tmp_path, "train", 128, 48, stride=2)
    assert [t.key for t in stride2] == ["bad-honnef_000000_000012"]
    assert Path(stride2[0].next).name == "bad-honnef_000000_000014_leftImg8bit.png"
    assert len(skipped2) == 10

    _frame(tmp_path, "aachen", 3, 1)
    _frame(tmp_path, "aachen", 3, 2)
    _frame(tmp_path, "aachen", 3, 3)
    with pytest.raises(UserError, match="aachen_000003_000002_camera.json"):
        enumerate_cityscapes_triplets(tmp_path, "train", 128, 48)


def test_real_cityscapes_frames(real_data: Path) -> None:
    frames = list_sequence_frames(real_data / "cityscapes", "val", image_dir="leftImg8bit")
    assert {k: sorted(v) for k, v in frames.items()} == {("frankfurt", "000000"): [2196, 3025]}
    path = frames[("frankfurt", "000000")][2196]
    assert png_size(path) == (2048, 1024)
    triplets, skipped = enumerate_cityscapes_triplets(real_data / "cityscapes", "val", 512, 192, image_dir="leftImg8bit")
    assert triplets == [] and [s.key for s in skipped] == ["frankfurt_000000_002196", "frankfurt_000000_003025"]
    image = cv2.imread(str(path))
    cropped, _ = crop_hood(image, np.eye(3))
    assert cropped.shape == (768, 2048, 3)
