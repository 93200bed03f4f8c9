"""Rigid flow of a ``kind: train`` checkpoint: where its depth and pose say each pixel of frame t goes.

The checkpoint's DepthNet runs on the full frame t (finest disparity, ``disp_to_depth`` with the
checkpoint config's depth range) and its PoseNet on the full pair (t, t+1) (axis-angle and
translation, camera t -> t+1), as the trainer uses them on full frames
(:mod:`jdof_pipe.train.baseline`); with the sample's own K,
:func:`jdof_pipe.geometry.flow_from_depth_pose` gives the flow the scene would have if nothing in it
moved. Where the FlowNet's flow disagrees with it, something moves
(:mod:`jdof_pipe.segmentation.rigid`). Both nets run in eval mode under ``torch.inference_mode``.
``backward=True`` gives the rigid flow t -> t-1 instead: the same depth of frame t and the inverse of
the PoseNet's pose for the pair (t-1, t), as the trainer warps frame t-1 (monodepth2's order).

A point that lands behind camera t+1 has no meaningful rigid flow; its projection (through a depth
clamped near 0) is clipped to +-:data:`LIMIT_PX`, so the float16 arrays the ``flow`` stage writes
stay finite.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import torch

from jdof_pipe.errors import UserError
from jdof_pipe.flow.batches import check_frames, frame_batches
from jdof_pipe.flow.checkpoint import CheckpointFlow
from jdof_pipe.device import resolve_device
from jdof_pipe.geometry import flow_from_depth_pose, invert_pose, pose_vec_to_mat
from jdof_pipe.models import disp_to_depth
from jdof_pipe.predict.load import load_depth_pose

LIMIT_PX = 60000.0  # below float16's largest finite value (65504)
POSE_MIN_SIZE = 32   # the PoseNet's VGG-16 encoder pools five times


class RigidFlow:
    """``RigidFlow(path, device="auto")``: the rigid flow t -> t+1 (or t -> t-1) of a train
    checkpoint's DepthNet and PoseNet; call ``flow_batch`` on frames and K, or ``flow_many`` on shard
    samples."""

    def __init__(self, path: str | Path, device: str = "auto") -> None:
        self.path = Path(path)
        self.device = resolve_device(device, where=f"{self.path}: device")
        self.depth, self.pose, self.config = load_depth_pose(self.path, self.device)
        self.min_size = max(2 ** len(self.config.depth.widths), POSE_MIN_SIZE)

    def flow_batch(self, cur: np.ndarray, nxt: np.ndarray, K: np.ndarray, backward: bool = False) -> np.ndarray:
        """cur, nxt: ``(B, H, W, 3)`` uint8 RGB, K: ``(B, 3, 3)`` at that size -> ``(B, H, W, 2)``
        float32 rigid flow t -> t+1 in pixels (channel 0 = u), clipped to +-:data:`LIMIT_PX`.
        ``backward``: ``nxt`` is frame t-1 and the flow goes t -> t-1 (pose: the inverse of the
        PoseNet's (t-1, t))."""
        if cur.shape != nxt.shape or cur.ndim != 4 or cur.shape[-1] != 3 or K.shape != (cur.shape[0], 3, 3):
            raise ValueError(f"expected two (B, H, W, 3) arrays and (B, 3, 3) K, got {cur.shape}, "
                             f"{nxt.shape} and {K.shape}")
        frames = [torch.from_numpy(np.ascontiguousarray(a)).to(self.device).permute(0, 3, 1, 2).float().div_(255.0)
                  for a in (cur, nxt)]
        Kt = torch.as_tensor(np.asarray(K, np.float32), device=self.device)
        with torch.inference_mode():
            _, depth = disp_to_depth(self.depth(frames[0])[0], self.config.min_depth, self.config.max_depth)
            if backward:
                T = invert_pose(pose_vec_to_mat(self.pose(torch.cat(frames[::-1], dim=1))))
            else:
                T = pose_vec_to_mat(self.pose(torch.cat(frames, dim=1)))
            flow = flow_from_depth_pose(depth, T, Kt).clamp_(-LIMIT_PX, LIMIT_PX)
        return np.ascontiguousarray(flow.permute(0, 2, 3, 1).float().cpu().numpy())

    def flow_many(self, samples: Iterable[Mapping[str, Any]], batch_size: int = 8,
                  backward: bool = False) -> dict[str, np.ndarray]:
        """``{key: (H, W, 2) float32}`` for samples with ``key``, ``cur``, ``next`` (``prev`` when
        ``backward``; (H, W, 3) uint8 RGB) and ``K`` (3, 3), ``batch_size`` consecutive samples of
        one size at a time."""
        out: dict[str, np.ndarray] = {}
        if backward:
            samples = ({**s, "next": s["prev"]} for s in samples)
        for batch in frame_batches(samples, batch_size, self.check_sample):
            out.update(zip((str(s["key"]) for s in batch), self.flow_samples(batch, backward)))
        return out

    def check_sample(self, sample: Mapping[str, Any]) -> None:
        """UserError unless ``cur``/``next`` are (H, W, 3) uint8 frames of one size this checkpoint's
        nets take and ``K`` is a finite (3, 3) matrix."""
        key = str(sample["key"])
        check_frames(sample["cur"], sample["next"], key, self.min_size, self.path)
        K = np.asarray(sample.get("K"))
        if K.shape != (3, 3) or not np.isfinite(K).all():
            raise UserError(f"sample {key!r}: K must be a finite (3, 3) matrix, got shape {K.shape}")

    def flow_samples(self, batch: Sequence[Mapping[str, Any]], backward: bool = False) -> np.ndarray:
        """``(B, H, W, 2)`` float32 rigid flows of checked samples of one size (``cur``, ``next``, ``K``;
        ``backward``: ``next`` holds frame t-1)."""
        return self.flow_batch(*(np.stack([np.asarray(s[f]) for s in batch]) for f in ("cur", "next", "K")),
                               backward=backward)


def flow_and_rigid(samples: Iterable[Mapping[str, Any]], flow: CheckpointFlow, rigid: RigidFlow,
                   batch_size: int = 8) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """One pass over the samples (each decoded once): ``({key: FlowNet flow}, {key: rigid flow})``,
    both ``(H, W, 2)`` float32 px."""
    flows: dict[str, np.ndarray] = {}
    rigids: dict[str, np.ndarray] = {}

    def check(s: Mapping[str, Any]) -> None:
        flow.check_sample(s)
        rigid.check_sample(s)

    for batch in frame_batches(samples, batch_size, check):
        keys = [str(s["key"]) for s in batch]
        flows.update(zip(keys, flow.flow_samples(batch)))
        rigids.update(zip(keys, rigid.flow_samples(batch)))
    return flows, rigids
