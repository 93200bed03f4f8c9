"""What ``jdof-pipe predict`` reads: image files, folders of images, or video files.

Each folder and each video is one *sequence* (consecutive frames give the flow); loose image
arguments form one more sequence, in the order given. Frames are read lazily, one at a time.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

import cv2
import numpy as np

from jdof_pipe.data.frames import read_rgb
from jdof_pipe.errors import UserError

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".tif", ".tiff", ".webp")
VIDEO_EXTS = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")
Frame = tuple[str, np.ndarray]  # (output stem, (H, W, 3) uint8 RGB)


@dataclass(frozen=True)
class InputSequence:
    """``name``: output sub-folder ("" = the output folder itself); ``count``: frames (a video's is
    the container's estimate); ``frames()``: an iterator of ``(stem, rgb)``."""

    name: str
    count: int
    frames: Callable[[], Iterator[Frame]]


def _images(paths: Sequence[Path]) -> Callable[[], Iterator[Frame]]:
    def gen() -> Iterator[Frame]:
        for p in paths:
            yield p.stem, read_rgb(p)
    return gen


def _video(path: Path) -> InputSequence:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise UserError(f"{path}: cannot open the video (unsupported or corrupt)")
    count = max(0, int(cap.get(cv2.CAP_PROP_FRAME_COUNT)))
    cap.release()

    def gen() -> Iterator[Frame]:
        cap = cv2.VideoCapture(str(path))
        try:
            i = 0
            while True:
                ok, bgr = cap.read()
                if not ok:
                    break
                yield f"{i:06d}", cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                i += 1
            if i == 0:
                raise UserError(f"{path}: the video has no readable frame")
        finally:
            cap.release()
    return InputSequence(path.stem, count, gen)


def _unique(stems: list[str], where: str) -> None:
    seen: set[str] = set()
    for s in stems:
        if s in seen:
            raise UserError(f"{where}: two inputs would both write outputs named {s!r}")
        seen.add(s)


def collect_inputs(paths: Sequence[str | Path]) -> list[InputSequence]:
    """Sequences for the command's INPUT arguments; a missing path, an empty folder or an unknown
    file type is a UserError naming it."""
    if not paths:
        raise UserError("predict: give at least one INPUT (image, folder or video)")
    loose: list[Path] = []
    seqs: list[InputSequence] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            imgs = sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() in IMAGE_EXTS)
            if not imgs:
                raise UserError(f"{p}: folder holds no image ({', '.join(IMAGE_EXTS)})")
            seqs.append(InputSequence(p.resolve().name, len(imgs), _images(imgs)))
        elif p.is_file() and p.suffix.lower() in IMAGE_EXTS:
            loose.append(p)
        elif p.is_file() and p.suffix.lower() in VIDEO_EXTS:
            seqs.append(_video(p))
        elif p.exists():
            raise UserError(f"{p}: not an image ({', '.join(IMAGE_EXTS)}) or video ({', '.join(VIDEO_EXTS)})")
        else:
            raise UserError(f"{p}: input not found")
    _unique([q.stem for q in loose], "predict")
    _unique([s.name for s in seqs], "predict (folder / video names)")
    if loose:
        seqs.insert(0, InputSequence("", len(loose), _images(loose)))
    return seqs
