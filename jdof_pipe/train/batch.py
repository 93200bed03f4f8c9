"""From streamed samples to a training batch on the device.

The reader yields ``prev``/``cur``/``next`` uint8 ``(3, H, W)``, ``K`` ``(3, 3)``, ``key``, ``pos``
and, once joined with a segment entry, ``labels`` uint8 ``(H, W)`` (and ``labels_t1``, frame t+1's,
where the entry has them; with a flow entry also ``flow`` float16 ``(H, W, 2)``). :func:`collate` stacks only
those (the ``meta`` dicts stay behind); :func:`to_device` converts frames to float on the device,
where the division by 255 is cheapest.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import torch
from torch import Tensor

FRAMES = ("prev", "cur", "next")


@dataclass
class Batch:
    """prev / cur / next ``(B, 3, H, W)`` float in [0, 1]; K ``(B, 3, 3)``; labels ``(B, H, W)``
    long (0 = primary region, 1..k dynamic) or None; keys: B sample keys; flow ``(B, 2, H, W)``
    float32 pixels, t -> t+1 (a cached flow entry, joined for ``flow_target: cached`` / ``initial``) or None;
    labels_t1 ``(B, H, W)`` long: the regions in frame t+1 (the segment stage's warped labels), or None
    (a mask entry without them); flow_valid ``(B, 1, H, W)`` bool: where ``flow`` is valid (a flow
    entry with ``fb_check: true``), or None."""

    prev: Tensor
    cur: Tensor
    next: Tensor
    K: Tensor
    labels: Tensor | None
    keys: list[str]
    flow: Tensor | None = None
    labels_t1: Tensor | None = None
    flow_valid: Tensor | None = None

    @property
    def size(self) -> int:
        return int(self.cur.shape[0])


def collate(samples: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Stack a list of reader samples: frames ``(B, 3, H, W)`` uint8, ``K`` ``(B, 3, 3)``,
    ``labels`` / ``labels_t1`` / ``flow_valid`` ``(B, H, W)`` uint8 when present, ``pos`` ``(B,)`` long, ``padded`` ``(B,)`` bool, ``key`` list."""
    out: dict[str, Any] = {f: torch.stack([s[f] for s in samples]) for f in FRAMES}
    out["K"] = torch.stack([torch.as_tensor(s["K"], dtype=torch.float32) for s in samples])
    for name in ("labels", "labels_t1"):
        if name in samples[0]:
            out[name] = torch.stack([s[name] for s in samples])
    if "flow" in samples[0]:
        out["flow"] = torch.stack([s["flow"] for s in samples])  # (B, H, W, 2) float16
    if "flow_valid" in samples[0]:
        out["flow_valid"] = torch.stack([s["flow_valid"] for s in samples])  # (B, H, W) uint8
    out["pos"] = torch.tensor([int(s["pos"]) for s in samples], dtype=torch.long)
    out["padded"] = torch.tensor([bool(s.get("padded", False)) for s in samples], dtype=torch.bool)
    out["key"] = [s["key"] for s in samples]
    return out


def to_device(raw: dict[str, Any], device: torch.device, channels_last: bool = False) -> Batch:
    """A collated batch as float frames on ``device`` (channels_last memory format on request)."""
    fmt = torch.channels_last if channels_last else torch.contiguous_format

    def frame(t: Tensor) -> Tensor:
        return (t.to(device, non_blocking=True).float() / 255.0).contiguous(memory_format=fmt)

    labels, labels_t1, valid = raw.get("labels"), raw.get("labels_t1"), raw.get("flow_valid")
    flow = raw.get("flow")
    if flow is not None:
        flow = flow.to(device, non_blocking=True).permute(0, 3, 1, 2).float().contiguous(memory_format=fmt)
    return Batch(prev=frame(raw["prev"]), cur=frame(raw["cur"]), next=frame(raw["next"]),
                 K=raw["K"].to(device, non_blocking=True),
                 labels=None if labels is None else labels.to(device, non_blocking=True).long(),
                 keys=list(raw["key"]), flow=flow,
                 labels_t1=None if labels_t1 is None else labels_t1.to(device, non_blocking=True).long(),
                 flow_valid=None if valid is None else valid.to(device, non_blocking=True).unsqueeze(1) > 0)
