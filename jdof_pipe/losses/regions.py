"""Region batches: the k+1 masked copies of every frame as one flat batch of N items.

Item i is region ``region_index[i]`` of sample ``sample_index[i]``; items are ordered by sample,
then region (0 = primary/static first). Empty regions are dropped, so samples with different k
share one batch without padding. Everything downstream (DepthNet, PoseNet, losses) runs on the
flat ``(N, ...)`` layout; :func:`composite` scatters per-item maps back to ``(B, ...)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass
class RegionBatch:
    """images_t / images_t1 ``(N, 3, H, W)``: frames with other regions zeroed; masks_t / masks_t1
    ``(N, 1, H, W)`` float {0, 1}; sample_index, region_index ``(N,)`` long; batch_size = B."""

    images_t: Tensor
    images_t1: Tensor
    masks_t: Tensor
    masks_t1: Tensor
    sample_index: Tensor
    region_index: Tensor
    batch_size: int


def masks_from_labels(labels: Tensor, num_regions: int | None = None) -> Tensor:
    """Label maps ``(B, H, W)`` int (0 = primary, 1..k dynamic, < 0 = no region) -> one-hot masks
    ``(B, R, H, W)`` float, R = ``num_regions`` or max label + 1."""
    labels = labels.long()
    r = int(labels.max().item()) + 1 if num_regions is None else num_regions
    ids = torch.arange(max(r, 1), device=labels.device).view(1, -1, 1, 1)
    return (labels.unsqueeze(1) == ids).float()


def build_region_batch(frames_t: Tensor, frames_t1: Tensor, masks_t: Tensor,
                       masks_t1: Tensor | None = None, drop_empty: bool = True) -> RegionBatch:
    """Masked copies of frames ``(B, 3, H, W)`` from region masks ``(B, R, H, W)``.

    ``masks_t1`` are the regions' masks in frame t+1; when None the frame-t masks are reused (the
    segmentation only labels frame t; a fair approximation for small inter-frame motion). With
    ``drop_empty`` a (sample, region) whose frame-t mask is empty is left out.
    """
    if masks_t1 is None:
        masks_t1 = masks_t
    b, r = masks_t.shape[:2]
    keep = (masks_t.flatten(2).sum(dim=2) > 0 if drop_empty
            else torch.ones(b, r, dtype=torch.bool, device=masks_t.device))
    sample_index, region_index = keep.nonzero(as_tuple=True)
    m_t = masks_t[sample_index, region_index].unsqueeze(1).to(frames_t.dtype)
    m_t1 = masks_t1[sample_index, region_index].unsqueeze(1).to(frames_t.dtype)
    return RegionBatch(images_t=frames_t[sample_index] * m_t, images_t1=frames_t1[sample_index] * m_t1,
                       masks_t=m_t, masks_t1=m_t1, sample_index=sample_index,
                       region_index=region_index, batch_size=b)


def composite(values: Tensor, masks: Tensor, sample_index: Tensor, batch_size: int) -> Tensor:
    """``out[b] = sum_{i: sample_index[i] = b} masks[i] * values[i]``.

    values ``(N, C, H, W)``, masks ``(N, 1, H, W)`` -> ``(B, C, H, W)``; e.g. the full depth map
    from region depths, or the synthesised flow from region flows.
    """
    out = values.new_zeros((batch_size,) + tuple(values.shape[1:]))
    return out.index_add(0, sample_index, values * masks)


def sum_over_regions(per_item: Tensor, sample_index: Tensor, batch_size: int) -> Tensor:
    """Per-item values ``(N,)`` summed per sample -> ``(B,)``."""
    return per_item.new_zeros(batch_size).index_add(0, sample_index, per_item)
