"""Step 3: fill approximately enclosed outlines and split the image into 8-connected regions.

The core (non-edge) pixels are labelled on a grid of ``block x block`` pixel blocks (a block is
core only when all its pixels are, so a one-pixel outline still separates); connectivity and
filling run on that grid (4x fewer pixels for ``block = 2``) and the labels are repeated back to
full resolution. The edge decision itself stays per pixel. Steps:

1. *Close the outlines*: a morphological opening of the core (= closing of the edge map) with a
   disk of diameter about ``bridge`` px, so a gap of up to about ``bridge`` px in an outline is
   bridged and the interior stays its own component.
2. 8-connected components of what is left of the core (``cv2.connectedComponents``).
3. Edge pixels (and the eroded margin) join the nearest component (:mod:`.fill`), i.e. each
   region is its filled outline; the outline band is split down the middle.
4. Regions under ``min_area`` px merge into the neighbour they share the longest border with.
5. Labels are renumbered by area: 0 = largest (the primary, static region), then 1..k.
"""

from __future__ import annotations

import cv2
import numpy as np

from jdof_pipe.segmentation.fill import UNLABELLED, fill_unlabelled

MAX_REGIONS = 255  # labels 0..254; 255 marks holes while labelling, so uint8 always suffices
# In a finished label map 255 marks a pixel of no region (contact mode's ``unconfirmed: ignore``):
# neither static nor dynamic, so training leaves it out of every loss but the smoothness term.
IGNORE = 255
_SHIFT_DOWN = np.concatenate([[UNLABELLED], np.arange(255)]).astype(np.uint8)  # 0 -> hole, i -> i-1


def dynamic_count(labels: np.ndarray) -> int:
    """The number of dynamic regions (labels 1..254) present in a label map ``(H, W)``."""
    present = np.bincount(labels.ravel().astype(np.int64), minlength=256)[1:IGNORE]
    return int((present > 0).sum())


def block_core(core: np.ndarray, block: int) -> np.ndarray:
    """Min-pool a core mask onto ``block x block`` blocks.

    core: ``(H, W)`` uint8 {0, 255} -> ``(ceil(H / block), ceil(W / block))`` uint8 {0, 255},
    255 where every pixel of the block is core (a partial last block replicates its border).
    """
    if block == 1:
        return core
    h, w = core.shape
    ph, pw = -h % block, -w % block
    if ph or pw:
        core = cv2.copyMakeBorder(core, 0, ph, 0, pw, cv2.BORDER_REPLICATE)
    if block == 2:  # the SIMD 2x2 mean; it is 255 only when all four pixels are
        mean = cv2.resize(core, ((w + pw) // 2, (h + ph) // 2), interpolation=cv2.INTER_AREA)
        return cv2.compare(mean, 255, cv2.CMP_EQ)
    hb, wb = (h + ph) // block, (w + pw) // block
    return np.ascontiguousarray(core.reshape(hb, block, wb, block).min(axis=(1, 3)))


def areas(labels: np.ndarray) -> np.ndarray:
    """Pixel count of each value 0..255 of a uint8 label map, int64 ``(256,)``."""
    return cv2.calcHist([labels], [0], None, [256], [0, 256]).ravel().astype(np.int64)


def components(grid: np.ndarray, max_regions: int = MAX_REGIONS) -> np.ndarray:
    """8-connected components of a {0, 255} mask as uint8 labels, 255 = not in any component.

    grid: ``(h, w)`` uint8 -> ``(h, w)`` uint8 labels 0.. in scan order of the components; with
    more than ``max_regions`` components only the largest ``max_regions`` are kept (by area).
    """
    h, w = grid.shape
    ltype = cv2.CV_16U if ((h + 1) // 2) * ((w + 1) // 2) < 65535 else cv2.CV_32S  # max count fits
    n, lab = cv2.connectedComponents(grid, connectivity=8, ltype=ltype)
    if n - 1 <= max_regions:
        return cv2.LUT(lab.astype(np.uint8), _SHIFT_DOWN)
    count = np.bincount(lab.ravel(), minlength=n)[1:]
    keep = np.sort(np.argsort(-count, kind="stable")[:max_regions])  # largest, in scan order
    lut = np.full(n, UNLABELLED, np.uint8)
    lut[keep + 1] = np.arange(keep.size, dtype=np.uint8)
    return lut[lab]


def shared_borders(labels: np.ndarray) -> np.ndarray:
    """``(256, 256)`` int64: ``out[i, j]`` = number of 4-adjacent pixel pairs with labels i and j
    (symmetric, zero diagonal) in a uint8 label map."""
    codes = []
    for a, b in ((labels[:, :-1], labels[:, 1:]), (labels[:-1, :], labels[1:, :])):
        diff = a != b
        ai, bi = a[diff].astype(np.int64), b[diff].astype(np.int64)
        codes += [ai * 256 + bi, bi * 256 + ai]
    return np.bincount(np.concatenate(codes), minlength=65536).reshape(256, 256)


def drop_small(labels: np.ndarray, area: np.ndarray, min_area: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge every region under ``min_area`` px into the neighbour it shares the longest border with.

    labels: ``(h, w)`` uint8 without holes, ``area``: its :func:`areas`. The largest region is always
    kept; a small region whose neighbours are all small follows its neighbour's merge. Returns
    ``(labels, area)`` (the inputs themselves when nothing is small); labels are not renumbered.
    """
    small = (area > 0) & (area < min_area)
    small[int(np.argmax(area))] = False
    if not small.any():
        return labels, area
    idx = np.flatnonzero(small)
    rows = shared_borders(labels)[idx]                # (k, 256) border lengths of the small ones
    to_kept = np.where(small[None, :], 0, rows)
    choice = np.where(to_kept.any(axis=1), to_kept.argmax(axis=1), rows.argmax(axis=1))
    target = np.arange(256)
    touches = rows.any(axis=1)
    target[idx[touches]] = choice[touches]
    for _ in range(256):  # follow chains of small regions to a kept one
        nxt = target[target]
        if (nxt == target).all():
            break
        target = nxt
    if small[target].any():  # unresolved (no kept region in reach): grow the neighbours in
        lut = np.where(small[target], UNLABELLED, target).astype(np.uint8)
        out = fill_unlabelled(cv2.LUT(labels, lut))
        return out, areas(out)
    merged = np.bincount(target, weights=area, minlength=256).astype(np.int64)
    return cv2.LUT(labels, target.astype(np.uint8)), merged


def sort_by_area(labels: np.ndarray, area: np.ndarray, primary: np.ndarray | None = None) -> np.ndarray:
    """Renumber a uint8 label map 0..k by decreasing ``area`` (ties: the smaller old label first).

    primary: optional bool ``(256,)``; the labels it marks merge into label 0 (e.g. all static
    parts) and the others become 1..k by area (0..k when no primary label is present). Returns a
    new ``(h, w)`` uint8 map.
    """
    order = np.lexsort((np.arange(256), -area))
    order = order[area[order] > 0]
    lut = np.zeros(256, np.uint8)
    if primary is None:
        lut[order] = np.arange(order.size, dtype=np.uint8)
    else:
        rest = order[~primary[order]]
        first = 1 if rest.size < order.size else 0  # no primary pixel at all: the largest is 0
        lut[rest] = np.arange(first, first + rest.size, dtype=np.uint8)
    return cv2.LUT(labels, lut)


def upsample(labels: np.ndarray, block: int, shape: tuple[int, int]) -> tuple[np.ndarray, bool]:
    """Repeat each grid label over its ``block x block`` pixels and crop to ``shape = (H, W)``.

    Returns ``(labels (H, W) uint8, cropped)``; cropped is True when a partial last block was cut,
    which can change the areas' order.
    """
    if block == 1:
        return labels, False
    h, w = labels.shape
    if block == 2:  # label * 257 as uint16 holds the label in both bytes: each column twice
        wide = (labels.astype(np.uint16) * np.uint16(257)).view(np.uint8)
        full = np.empty((h, 2, 2 * w), np.uint8)
        full[:] = wide[:, None, :]  # each row twice
        full = full.reshape(2 * h, 2 * w)
    else:
        full = cv2.resize(labels, (w * block, h * block), interpolation=cv2.INTER_NEAREST)
    if full.shape == tuple(shape):
        return full, False
    return np.ascontiguousarray(full[:shape[0], :shape[1]]), True


def label_regions(core: np.ndarray, min_area: float, bridge: float = 8.0, block: int = 2) -> np.ndarray:
    """Core mask -> region labels (the module docstring's steps 1-5).

    core: ``(H, W)`` uint8 {0, 255} (255 = not an edge); min_area in px of this image; bridge: the
    outline gap (px) to close. Returns ``(H, W)`` uint8 labels 0..k (k <= 254), 0 = largest.
    """
    h, w = core.shape
    grid = block_core(core, block)
    r = int(round(bridge / (2 * block)))
    if r > 0:
        disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        grid = cv2.morphologyEx(grid, cv2.MORPH_OPEN, disk, borderType=cv2.BORDER_REPLICATE)
    lab = fill_unlabelled(components(grid))
    lab, area = drop_small(lab, areas(lab), min_area / block**2)
    lab, cropped = upsample(sort_by_area(lab, area), block, (h, w))
    return sort_by_area(lab, areas(lab)) if cropped else lab
