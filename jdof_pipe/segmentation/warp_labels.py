"""Frame t+1's region labels: frame t's label map forward-warped by the flow t -> t+1.

The paper segments both frames of a pair; the segment stage labels frame t and carries its
regions into t+1 by the flow it segmented (DESIGN §4: ``flow[v, u]`` is where pixel (u, v) of t
is in t+1). Each pixel p of frame t goes to ``floor(p + flow(p) + 0.5)`` (round half up: a
uniform shift of 2.5 px moves every pixel by 3, where round-half-to-even would alternate 2 and 3
and tear 1-px gaps); targets outside the image are dropped.

Where several pixels land on one target, a dynamic label (> 0) beats 0 (a moving object occludes
what it moves in front of, the usual case), and among dynamic ones the larger flow magnitude wins
(in a forward-moving camera's view the nearer surface moves more, and the nearer surface is
the one seen); ties go to the smaller label (the larger region). Forward splatting of a
stretching region (one coming nearer) leaves 1-px holes, which nobody or the background behind
it lands on: each dynamic region's warped mask is closed with a 3x3 kernel and the closing takes
the pixels of label 0 it covers (the same rule as a collision: the moving region is in front),
never another dynamic region's. A 3x3 closing fills 1-px gaps and notches only: it leaves a
straight or convex outline where it is. Every other pixel nobody lands on (what the motion
uncovers) takes label 0.
"""

from __future__ import annotations

import cv2
import numpy as np

CLOSE_KERNEL = np.ones((3, 3), np.uint8)


def _targets(flow: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flat target index of every pixel ``(H*W,)`` int64 and whether it lands inside ``(H*W,)`` bool."""
    h, w = flow.shape[:2]
    v, u = np.mgrid[0:h, 0:w]
    tu = np.floor(u + flow[..., 0].astype(np.float64) + 0.5).ravel()
    tv = np.floor(v + flow[..., 1].astype(np.float64) + 0.5).ravel()
    inside = np.isfinite(tu) & np.isfinite(tv) & (tu >= 0) & (tu < w) & (tv >= 0) & (tv < h)
    tu, tv = np.where(inside, tu, 0).astype(np.int64), np.where(inside, tv, 0).astype(np.int64)
    return tv * w + tu, inside


def splat_labels(labels: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Forward splat without hole filling: ``(H, W)`` uint8 labels of t+1, 0 where nobody lands.
    Collision rule: module docstring.

    labels ``(H, W)`` uint8 (0 = primary, 1..k dynamic); flow ``(H, W, 2)`` px, t -> t+1."""
    if labels.ndim != 2 or flow.shape != (*labels.shape, 2):
        raise ValueError(f"warp_labels: labels {labels.shape} and flow {flow.shape} are not (H, W) and (H, W, 2)")
    target, inside = _targets(flow)
    lab = labels.ravel()
    mag = np.hypot(flow[..., 0], flow[..., 1]).ravel().astype(np.float64)
    src = np.flatnonzero(inside)
    # sort by target, then by priority (dynamic, larger motion, smaller label): the last of each
    # target's run wins
    order = np.lexsort((-lab[src].astype(np.int64), mag[src], lab[src] > 0, target[src]))
    src = src[order]
    tgt = target[src]
    last = np.ones(len(tgt), bool)
    last[:-1] = tgt[1:] != tgt[:-1]
    out = np.zeros(labels.size, np.uint8)
    out[tgt[last]] = lab[src[last]]
    return out.reshape(labels.shape)


def warp_labels(labels: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Frame t+1's labels ``(H, W)`` uint8 from frame t's ``labels`` ``(H, W)`` uint8 and the flow
    ``(H, W, 2)`` px t -> t+1: forward splat, then each dynamic region's 3x3 closing fills its
    1-px holes (module docstring)."""
    out = splat_labels(labels, flow)
    for r in np.unique(out[out > 0]):  # label order: a hole two regions' closings share goes to the larger
        closed = cv2.morphologyEx((out == r).astype(np.uint8), cv2.MORPH_CLOSE, CLOSE_KERNEL) > 0
        out[closed & (out == 0)] = r
    return out
