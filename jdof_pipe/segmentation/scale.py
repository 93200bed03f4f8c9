"""Resolution scaling of the segmentation's pixel sizes (the paper states them at 352 x 1216).

The paper's mean-filter kernels (3, 5, 9), the outline gap to bridge and the labelling grid are
lengths in pixels of a 1216 px wide image. A flow *gradient* in px/px is scale free for smooth flow
(a flow and the distance it changes over both shrink with the image), and a flow *step* of ``d`` px
smoothed by a kernel ``k`` px wide reads about ``d / k`` px/px: when the image is ``s`` times as wide,
``d`` shrinks by ``s``, so ``k`` must too for the threshold (0.5 px/px) to mean the same thing. So
with ``s = W / 1216`` (the paper does not say, this is jdof-pipe's reading):

* each kernel ``k`` becomes the odd size nearest ``k * s`` (at least 1): (3, 5, 9) at 1216,
  (1, 3, 5) at 608, (1, 1, 3) at 416;
* the bridged outline gap becomes ``bridge * s`` px;
* the labelling grid block becomes ``round(block * s)`` px (at least 1): 2 x 2 blocks at the
  paper's size, where the speed matters, per pixel below about 900 px width, where a car is only a
  few hundred pixels.
"""

from __future__ import annotations

REFERENCE_WIDTH = 1216


def width_scale(width: int) -> float:
    """``width / 1216``: the factor that takes the paper's pixel sizes to an image ``width`` wide."""
    return width / REFERENCE_WIDTH


def scale_kernels(kernels: tuple[int, ...], s: float) -> tuple[int, ...]:
    """Each odd kernel size ``k`` -> the odd size nearest ``k * s`` (ties round up), at least 1."""
    return tuple(max(1, 2 * int((k * s - 1) / 2 + 0.5) + 1) for k in kernels)


def scale_block(block: int, s: float) -> int:
    """The labelling grid's block size at scale ``s``: ``round(block * s)``, at least 1."""
    return max(1, int(block * s + 0.5))
