"""``jdof-pipe predict``'s work: every sequence in batches through DepthNet and FlowNet, files out.

Frames go through the DepthNet ``batch_size`` at a time; the flow pairs (each frame with the next
frame of its sequence, when both have one size) through the FlowNet in the same windows. Only one
window of frames (plus the previous window's last frame) is in memory, so videos of any length work.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np

from jdof_pipe.errors import UserError
from jdof_pipe.predict.inputs import Frame, InputSequence
from jdof_pipe.predict.outputs import depth_at, write_depth, write_flow, write_preview

Predict = Callable[[list], list]


@dataclass
class PredictCounts:
    frames: int = 0
    flows: int = 0


@dataclass
class _Pending:
    """A frame whose preview waits for its flow (which needs the next frame)."""

    stem: str
    rgb: np.ndarray
    depth: np.ndarray


def _windows(frames: Iterator[Frame], size: int) -> Iterator[list[Frame]]:
    window: list[Frame] = []
    for f in frames:
        window.append(f)
        if len(window) == size:
            yield window
            window = []
    if window:
        yield window


def _sequence(seq: InputSequence, out: Path, depth: Predict, flow: Predict | None, batch_size: int,
              counts: PredictCounts, step: Callable[[int], None]) -> None:
    folder = out / seq.name if seq.name else out
    pending: _Pending | None = None
    for window in _windows(seq.frames(), batch_size):
        disps = depth([rgb for _, rgb in window])
        current = []
        for (stem, rgb), disp in zip(window, disps):
            d = depth_at(disp, rgb.shape[:2])
            write_depth(folder, stem, d)
            current.append(_Pending(stem, rgb, d))
        chain = ([pending] if pending is not None else []) + current
        pairs = [(a, b) for a, b in zip(chain, chain[1:]) if a.rgb.shape == b.rgb.shape]
        flows = dict(zip([a.stem for a, _ in pairs], flow([(a.rgb, b.rgb) for a, b in pairs]))) if flow else {}
        for a in chain[:-1]:
            f = flows.get(a.stem)
            if f is not None:
                write_flow(folder, a.stem, f)
                counts.flows += 1
            write_preview(folder, a.stem, a.rgb, a.depth, f)
        pending = chain[-1]
        counts.frames += len(window)
        step(len(window))
    if pending is not None:
        write_preview(folder, pending.stem, pending.rgb, pending.depth, None)


def predict_sequences(sequences: Sequence[InputSequence], out: Path, depth: Predict, flow: Predict | None,
                      batch_size: int = 8, step: Callable[[int], None] = lambda n: None) -> PredictCounts:
    """Write depth (png + npy), flow (png) and previews for every frame; ``step(n)`` after each window."""
    if batch_size < 1:
        raise UserError(f"predict: --batch-size must be >= 1, got {batch_size}")
    counts = PredictCounts()
    for seq in sequences:
        _sequence(seq, Path(out), depth, flow, batch_size, counts, step)
    return counts
