"""The Cityscapes sequence layout, camera intrinsics, the hood crop and triplets.

::

    <root>/leftImg8bit_sequence/<split>/<city>/<city>_<seq>_<frame>_leftImg8bit.png
    <root>/camera/<split>/<city>/<city>_<seq>_<frame>_camera.json   intrinsic: fx, fy, u0, v0

The camera package has one json per annotated frame, not per sequence frame: a frame without
its own json uses the first (by name) json of the same ``<city>_<seq>``. The intrinsics are
those of the full 2048x1024 image; images stored at another size get K scaled to theirs.
The bottom 25 % of a frame shows the ego car's hood and is cropped before resizing.
"""

from __future__ import annotations

import json
import re
import struct
from pathlib import Path

import numpy as np

from jdof_pipe.data.calib import scale_intrinsics
from jdof_pipe.data.triplet import Skipped, Triplet, k_tuple, sanitize_key
from jdof_pipe.errors import UserError

CITYSCAPES_SIZE = (2048, 1024)
_FRAME = re.compile(r"(?P<city>.+)_(?P<seq>[0-9]{6})_(?P<frame>[0-9]{6})_leftImg8bit\.png")
Snippets = dict[tuple[str, str], dict[int, Path]]


def list_sequence_frames(root: str | Path, split: str, image_dir: str = "leftImg8bit_sequence") -> Snippets:
    """``{(city, seq): {frame: path}}`` of every frame under ``<root>/<image_dir>/<split>``."""
    base = Path(root) / image_dir / split
    if not base.is_dir():
        raise UserError(f"{base}: Cityscapes image folder not found")
    out: Snippets = {}
    for city in sorted(p for p in base.iterdir() if p.is_dir()):
        for path in sorted(city.iterdir()):
            m = _FRAME.fullmatch(path.name)
            if m and m["city"] == city.name:
                out.setdefault((m["city"], m["seq"]), {})[int(m["frame"])] = path
    return out


def camera_json_path(root: str | Path, split: str, city: str, seq: str, frame: int) -> Path | None:
    """The frame's ``_camera.json``, else the first one of its ``<city>_<seq>``, else None."""
    folder = Path(root) / "camera" / split / city
    exact = folder / f"{city}_{seq}_{frame:06d}_camera.json"
    if exact.is_file():
        return exact
    same_seq = sorted(folder.glob(f"{city}_{seq}_[0-9][0-9][0-9][0-9][0-9][0-9]_camera.json"))
    return same_seq[0] if same_seq else None


def read_camera_json(path: str | Path) -> np.ndarray:
    """K ``(3, 3)`` float64 from a Cityscapes camera json's ``intrinsic`` (fx, fy, u0, v0)."""
    path = Path(path)
    try:
        intr = json.loads(path.read_text(encoding="utf-8"))["intrinsic"]
        fx, fy, u0, v0 = (float(intr[k]) for k in ("fx", "fy", "u0", "v0"))
    except FileNotFoundError:
        raise UserError(f"{path}: camera file not found") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise UserError(
            f"{path}: not a Cityscapes camera json with intrinsic fx, fy, u0, v0 ({exc!r})"
        ) from None
    return np.array([[fx, 0.0, u0], [0.0, fy, v0], [0.0, 0.0, 1.0]])


def hood_crop_box(size: tuple[int, int], fraction: float = 0.25) -> tuple[int, int, int, int]:
    """``(left, top, right, bottom)`` keeping the top ``1 - fraction`` of a ``(w, h)`` image."""
    if not 0.0 <= fraction < 1.0:
        raise UserError(f"hood crop fraction must be in [0, 1), got {fraction}")
    w, h = size
    return 0, 0, w, int(round(h * (1.0 - fraction)))


def crop_hood(image: np.ndarray, K: np.ndarray, fraction: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """Crop the bottom ``fraction`` of ``image (H, W[, C])``; return it and its K ``(3, 3)``.

    The crop keeps the top-left origin, so K is unchanged (a copy).
    """
    _, _, _, bottom = hood_crop_box((image.shape[1], image.shape[0]), fraction)
    return image[:bottom], np.array(K, dtype=np.float64)


def png_size(path: Path) -> tuple[int, int]:
    """``(w, h)`` from a PNG header, without decoding the image."""
    with open(path, "rb") as f:
        head = f.read(24)
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        raise UserError(f"{path}: not a PNG file")
    w, h = struct.unpack(">II", head[16:24])
    return int(w), int(h)


def enumerate_cityscapes_triplets(
    root: str | Path, split: str, width: int, height: int, stride: int = 1,
    crop_fraction: float = 0.25, image_dir: str = "leftImg8bit_sequence",
) -> tuple[list[Triplet], list[Skipped]]:
    """Triplets ``(t - stride, t, t + stride)`` within each ``<city>_<seq>`` snippet.

    Frames lacking a neighbour (snippet ends) are listed as skipped; a triplet whose camera
    json cannot be found is a UserError naming the expected path.
    """
    if stride < 1 or width < 1 or height < 1:
        raise UserError(f"need stride >= 1 and a positive size, got stride {stride}, {width}x{height}")
    triplets: list[Triplet] = []
    skipped: list[Skipped] = []
    for (city, seq), frames in list_sequence_frames(root, split, image_dir).items():
        for f, cur in frames.items():
            key = sanitize_key(f"{city}_{seq}_{f:06d}")
            prev, nxt = frames.get(f - stride), frames.get(f + stride)
            if prev is None or nxt is None:
                skipped.append(Skipped(key, f"no frame t-{stride} or t+{stride} in snippet {city}_{seq}"))
                continue
            cam = camera_json_path(root, split, city, seq, f)
            if cam is None:
                raise UserError(f"{Path(root) / 'camera' / split / city / f'{key}_camera.json'}: not found")
            orig = png_size(cur)
            box = hood_crop_box(orig, crop_fraction)
            K = scale_intrinsics(read_camera_json(cam), CITYSCAPES_SIZE, orig)
            K = scale_intrinsics(K, (box[2], box[3]), (width, height))
            triplets.append(Triplet(
                key=key, dataset="cityscapes", drive=f"{city}_{seq}", frame=f, side="l",
                prev=str(prev), cur=str(cur), next=str(nxt), K=k_tuple(K), orig_size=orig,
                size=(int(width), int(height)), crop_box=box,
            ))
    return triplets, skipped
