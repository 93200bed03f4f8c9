"""FlowNet inference from a checkpoint file: batched forward flow t -> t+1, CPU or GPU.

The checkpoint is read only through :func:`jdof_pipe.checkpoint.load_flownet` (``weights_only``
loading; a corrupt file or another architecture is a UserError naming the file). The net runs in
eval mode under ``torch.inference_mode``. Its output at scale ``s`` (pixels of that scale) is
brought to the input's resolution and to full-resolution pixels with ``resize_flow``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import torch

from jdof_pipe.checkpoint import load_flownet
from jdof_pipe.errors import UserError
from jdof_pipe.flow.batches import check_frames, frame_batches
from jdof_pipe.device import resolve_device
from jdof_pipe.geometry.flow import resize_flow


class CheckpointFlow:
    """``CheckpointFlow(path, device="auto", scale=0)``; call it on frames, or ``flow_many`` on samples.

    ``scale`` picks the FlowNet output used (0 = finest, the input's own resolution); the result
    is always ``(H, W, 2)`` float32 in pixels of the input frames, channel 0 = u (DESIGN §4).
    """

    def __init__(self, path: str | Path, device: str = "auto", scale: int = 0) -> None:
        self.path = Path(path)
        self.device = resolve_device(device, where=f"{self.path}: device")
        self.net = load_flownet(self.path, self.device)
        self.net.requires_grad_(False)
        if not 0 <= scale < self.net.num_scales:
            raise UserError(f"{self.path}: scale {scale} outside the checkpoint's {self.net.num_scales} scales")
        self.scale = int(scale)
        self.min_size = 2 ** len(self.net.unet.widths)  # reflection padding needs >= 2 px at the coarsest level

    def flow_batch(self, cur: np.ndarray, nxt: np.ndarray) -> np.ndarray:
        """cur, nxt: ``(B, H, W, 3)`` uint8 RGB -> ``(B, H, W, 2)`` float32 flow t -> t+1 in pixels."""
        if cur.shape != nxt.shape or cur.ndim != 4 or cur.shape[-1] != 3:
            raise ValueError(f"expected two (B, H, W, 3) arrays of one shape, got {cur.shape} and {nxt.shape}")
        h, w = cur.shape[1:3]
        pair = torch.from_numpy(np.concatenate((cur, nxt), axis=-1)).to(self.device)
        pair = pair.permute(0, 3, 1, 2).float().div_(255.0)
        with torch.inference_mode():
            flow = resize_flow(self.net(pair)[self.scale], (h, w))
        return np.ascontiguousarray(flow.permute(0, 2, 3, 1).float().cpu().numpy())

    def __call__(self, cur: np.ndarray, nxt: np.ndarray) -> np.ndarray:
        """One pair: ``(H, W, 3)`` uint8 RGB each -> ``(H, W, 2)`` float32."""
        self._check(cur, nxt, "<frame pair>")
        return self.flow_batch(cur[None], nxt[None])[0]

    def flow_many(self, samples: Iterable[Mapping[str, Any]], batch_size: int = 8) -> dict[str, np.ndarray]:
        """``{key: (H, W, 2) float32}`` for samples with ``key``, ``cur``, ``next`` ((H, W, 3) uint8 RGB).

        Consecutive samples of one size go through the net together, ``batch_size`` at a time.
        """
        out: dict[str, np.ndarray] = {}
        for batch in frame_batches(samples, batch_size, self.check_sample):
            out.update(zip((str(s["key"]) for s in batch), self.flow_samples(batch)))
        return out

    def flow_samples(self, batch: Sequence[Mapping[str, Any]]) -> np.ndarray:
        """``(B, H, W, 2)`` float32 flows of checked samples of one size (``cur``, ``next``)."""
        return self.flow_batch(np.stack([s["cur"] for s in batch]), np.stack([s["next"] for s in batch]))

    def check_sample(self, sample: Mapping[str, Any]) -> None:
        """UserError unless the sample's ``cur`` and ``next`` are (H, W, 3) uint8 RGB frames this net takes."""
        self._check(sample["cur"], sample["next"], str(sample["key"]))

    def _check(self, cur: Any, nxt: Any, key: str) -> None:
        check_frames(cur, nxt, key, self.min_size, self.path)
