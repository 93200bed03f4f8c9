"""FlowNet inference from a checkpoint file: batched forward flow t -> t+1, CPU or GPU.

The checkpoint is read only through :func:`jdof_pipe.checkpoint.load_flownet` (``weights_only``
loading; a corrupt file or another architecture is a UserError naming the file). The net runs in
eval mode under ``torch.inference_mode``. Its output at scale ``s`` (pixels of that scale) is
brought to the input's resolution and to full-resolution pixels with ``resize_flow``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
import torch

from jdof_pipe.checkpoint import load_flownet
from jdof_pipe.errors import UserError
from jdof_pipe.flow.device import resolve_device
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
        if batch_size < 1:
            raise UserError(f"batch_size must be >= 1, got {batch_size}")
        out: dict[str, np.ndarray] = {}
        keys: list[str] = []
        curs: list[np.ndarray] = []
        nxts: list[np.ndarray] = []

        def flush() -> None:
            flows = self.flow_batch(np.stack(curs), np.stack(nxts))
            out.update(zip(keys, flows))
            for buf in (keys, curs, nxts):
                buf.clear()

        for s in samples:
            key = str(s["key"])
            self._check(s["cur"], s["next"], key)
            if key in out or key in keys:
                raise UserError(f"sample {key!r}: duplicate key")
            if curs and (len(curs) == batch_size or curs[0].shape != s["cur"].shape):
                flush()
            keys.append(key)
            curs.append(s["cur"])
            nxts.append(s["next"])
        if curs:
            flush()
        return out

    def _check(self, cur: Any, nxt: Any, key: str) -> None:
        for name, a in (("cur", cur), ("next", nxt)):
            if not isinstance(a, np.ndarray) or a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
                desc = f"{a.dtype} {a.shape}" if isinstance(a, np.ndarray) else type(a).__name__
                raise UserError(f"sample {key!r}: frame {name} must be (H, W, 3) uint8 RGB, got {desc}")
        if cur.shape != nxt.shape:
            raise UserError(f"sample {key!r}: frames differ in size ({cur.shape} vs {nxt.shape})")
        if min(cur.shape[:2]) < self.min_size:
            raise UserError(f"sample {key!r}: frames of {cur.shape[1]}x{cur.shape[0]} are too small for "
                            f"{self.path} (at least {self.min_size} px per side)")
