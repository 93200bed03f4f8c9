"""A small Cityscapes-layout sequence set (for pre-training), rendered with the ego car's bonnet.

Under ``<prefix>/`` (``<seq>``, ``<frame>`` 6 digits)::

    leftImg8bit_sequence/<split>/<city>/<city>_<seq>_<frame>_leftImg8bit.png
    camera/<split>/<city>/<city>_<seq>_<frame>_camera.json     one per frame

The json's ``intrinsic`` (fx, fy, u0, v0) is that of the full 2048x1024 Cityscapes image, as in the
real camera files; the rendering K is it scaled to the image size (``jdof_pipe.data.calib``'s
centre-aligned rule), so a reader that scales it back gets the exact K.
"""

from __future__ import annotations

import json

import numpy as np

from jdof_pipe.data.synth.render import render
from jdof_pipe.data.synth.scene import Scene
from jdof_pipe.data.synth.writer import Sink, write_png

FULL_SIZE = (2048, 1024)
FULL_K = (2262.52, 2265.3017905988554, 1096.98, 513.137)  # fx, fy, u0, v0 of the real rig
CAMERA_HEIGHT = 1.22
FPS = 17.0
EXTRINSIC = {"baseline": 0.209313, "pitch": 0.038, "roll": 0.0, "x": 1.7, "y": 0.1, "yaw": -0.0195,
             "z": CAMERA_HEIGHT}


def normalised_intrinsics() -> tuple[float, float, float, float]:
    """``FULL_K`` as ``(fx/W, fy/H, cx', cy')`` (``camera.intrinsics`` convention)."""
    fx, fy, u0, v0 = FULL_K
    w, h = FULL_SIZE
    return fx / w, fy / h, (u0 + 0.5) / w, (v0 + 0.5) / h


def full_size_intrinsics(K: np.ndarray, size: tuple[int, int]) -> dict[str, float]:
    """K of an image of ``size = (w, h)`` mapped back to 2048x1024 (inverse of the resize rule)."""
    sx, sy = size[0] / FULL_SIZE[0], size[1] / FULL_SIZE[1]
    return {"fx": float(K[0, 0] / sx), "fy": float(K[1, 1] / sy),
            "u0": float((K[0, 2] + 0.5) / sx - 0.5), "v0": float((K[1, 2] + 0.5) / sy - 0.5)}


def write_sequence(sink: Sink, scene: Scene, seq: int, city: str, split: str, noise: float,
                   rng: np.random.Generator, prefix: str = "cityscapes") -> None:
    """Every frame of ``scene`` as sequence ``seq`` of ``city``."""
    camera = {"extrinsic": EXTRINSIC, "intrinsic": full_size_intrinsics(scene.K, (scene.width, scene.height))}
    text = json.dumps(camera, indent=4, sort_keys=True) + "\n"
    for i in range(scene.frames):
        stem = f"{city}_{seq:06d}_{i:06d}"
        frame = render(scene, i, noise=noise, rng=rng)
        write_png(sink(f"{prefix}/leftImg8bit_sequence/{split}/{city}/{stem}_leftImg8bit.png"), frame.rgb)
        sink(f"{prefix}/camera/{split}/{city}/{stem}_camera.json").write_text(text, encoding="utf-8")
