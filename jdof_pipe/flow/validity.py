"""Where a flow t -> t+1 can be trusted: it lands in the image (:func:`in_view`, also the rigid
segmentation's test, :mod:`jdof_pipe.segmentation.rigid`) and passes the forward-backward check
against the flow t+1 -> t.

A pixel's flow is valid when it lands inside frame t+1 and UnFlow's forward-backward test
(:func:`jdof_pipe.flow.occlusion.fb_occlusion`) finds the flow t+1 -> t at its target pointing back
to it. Where the target is occluded or leaves the view, or the flow method simply failed (DIS on a
large displacement at the image's side, where frame t+1 has nothing to match), the two flows
disagree. The flow stage's ``fb_check: true`` stores the mask; a training with ``flow_target:
cached`` / ``initial`` counts L_flow only where it is 1 (a target the flow method itself does not
confirm is no evidence about depth and pose).
"""

from __future__ import annotations

import numpy as np


def in_view(flow: np.ndarray, block: int, shape: tuple[int, int]) -> np.ndarray:
    """``(h, w)`` bool on the ``block`` grid: where the block centre, moved by ``flow`` ``(h, w, 2)``
    (px; the block means of a flow, or the flow itself with ``block`` 1), stays inside an image of
    ``shape = (H, W)``."""
    c = (block - 1) / 2.0
    x = np.arange(flow.shape[1], dtype=np.float32)[None, :] * block + c + flow[..., 0]
    y = np.arange(flow.shape[0], dtype=np.float32)[:, None] * block + c + flow[..., 1]
    return (x >= 0) & (x <= shape[1] - 1) & (y >= 0) & (y <= shape[0] - 1)


def flow_validity(forward: np.ndarray, reverse: np.ndarray) -> np.ndarray:
    """forward (t -> t+1), reverse (t+1 -> t): ``(H, W, 2)`` float px -> ``(H, W)`` uint8, 1 = valid
    (in view and not flagged by the forward-backward test)."""
    import torch

    from jdof_pipe.flow.occlusion import fb_occlusion

    f = np.asarray(forward, np.float32)
    fw = torch.from_numpy(np.ascontiguousarray(f.transpose(2, 0, 1)))[None]
    bw = torch.from_numpy(np.ascontiguousarray(np.asarray(reverse, np.float32).transpose(2, 0, 1)))[None]
    occluded = fb_occlusion(fw, bw)[0, 0].numpy()
    return (in_view(f, 1, f.shape[:2]) & ~occluded).astype(np.uint8)
