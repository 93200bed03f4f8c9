"""Step 1 of the paper's motion segmentation: mean-filter the flow three times (kernels 3, 5, 9).

The three box filters are applied as *one* separable pass with their composite kernel (the
convolution of the three boxes, ``sum(k) - len(k) + 1`` taps: 15 for 3, 5, 9). Convolution is
associative and every kernel is symmetric, so with OpenCV's default border (``BORDER_REFLECT_101``,
which a symmetric filter preserves) this equals three chained ``cv2.blur`` calls on the whole image,
borders included, up to float32 rounding; it is one read and one write of the flow instead of three.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

PAPER_KERNELS: tuple[int, ...] = (3, 5, 9)


@lru_cache(maxsize=16)
def composite_box_kernel(kernels: tuple[int, ...]) -> np.ndarray:
    """The 1-D kernel of chained mean filters ``kernels`` (odd sizes), float32 ``(sum(k)-len(k)+1,)``.

    ``()`` gives the identity ``[1.0]``. The result sums to 1.
    """
    out = np.ones(1, dtype=np.float64)
    for k in kernels:
        if k < 1 or k % 2 == 0:
            raise ValueError(f"mean-filter kernel sizes must be odd and >= 1, got {k}")
        out = np.convolve(out, np.full(k, 1.0 / k))
    out = out.astype(np.float32)
    out.setflags(write=False)
    return out


def smooth_flow(flow: np.ndarray, kernels: tuple[int, ...] = PAPER_KERNELS,
                out: np.ndarray | None = None) -> np.ndarray:
    """Mean-filter a flow field with each kernel of ``kernels`` in turn (k x k boxes).

    flow: ``(H, W, 2)`` float32 -> ``(H, W, 2)`` float32 (written into ``out`` when given). Both
    channels are filtered in the same pass; borders reflect (``BORDER_REFLECT_101``).
    """
    k = composite_box_kernel(tuple(kernels))
    if k.size == 1:
        if out is None:
            return flow.copy()
        np.copyto(out, flow)
        return out
    if min(flow.shape[:2]) < k.size // 2 + 1:
        # a reflection wider than the image: chain the boxes so each border is well defined
        res = flow
        for size in kernels:
            res = cv2.blur(res, (size, size))
        if out is None:
            return res
        np.copyto(out, res)
        return out
    return cv2.sepFilter2D(flow, cv2.CV_32F, k, k, dst=out, borderType=cv2.BORDER_REFLECT_101)
