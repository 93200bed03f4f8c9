"""The constant-depth reference: the same depth at every pixel, the floor a depth net must beat.

Under per-image median scaling (monocular evaluation) a constant prediction becomes each frame's GT
median at every valid pixel (then the protocol's clamp). It knows nothing about the image, so a
trained net that does not beat it on a metric has learnt nothing that metric can see. The synthetic
demo is the case in point: its trained net beats the untrained one on all seven metrics yet is
level with this row on AbsRel (0.422 against 0.416), while far better on RMS (8.97 against 10.90).
Without median scaling a constant has no meaningful scale, so the row is only scored with it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class ConstantDepth:
    """``predictor(images) -> [(h, w) float32 ones]``: a constant (scaled) disparity at the working
    ``size = (w, h)``, the interface of :class:`jdof_pipe.predict.DepthPredictor`."""

    def __init__(self, size: tuple[int, int]) -> None:
        self.size = (int(size[0]), int(size[1]))

    def __call__(self, images: Sequence[np.ndarray]) -> list[np.ndarray]:
        w, h = self.size
        return [np.ones((h, w), np.float32) for _ in images]
