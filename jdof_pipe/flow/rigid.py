"""Rigid flow of a ``kind: train`` checkpoint: where its depth and pose say each pixel of frame t goes.

The checkpoint's DepthNet runs on the full frame t (finest disparity, ``disp_to_depth`` with the
checkpoint config's depth range) and its PoseNet on the full pair (t, t+1) (axis-angle and
translation, camera t -> t+1), as the trainer uses them on full frames
(:mod:`jdof_pipe.train.baseline`); with the sample's own K,
:func:`jdof_pipe.geometry.flow_from_depth_pose` gives the flow the scene would have if nothing in it
moved. Where the FlowNet's flow disagrees with it, something moves
(:mod:`jdof_pipe.segmentation.rigid`). Both nets run in eval mode under ``torch.inference_mode``.
The ``_both`` methods also give the rigid flow t -> t-1, from the same DepthNet pass: the depth of
frame t and the inverse of the PoseNet's pose for the pair (t-1, t), as the trainer warps frame t-1
(monodepth2's order).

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
    """``RigidFlow(path, device="auto")``: the rigid flow t -> t+1 (``_both``: and t -> t-1) of a train
    checkpoint's DepthNet and PoseNet; call ``flow_batch`` on frames and K, or ``flow_many`` on shard
    samples."""

    def __init__(self, path: str | Path, device: str = "auto") -> None:
        self.path = Path(path)
        self.device = resolve_device(device, where=f"{self.path}: device")
        self.depth, self.pose, self.config = load_depth_pose(self.path, self.device)
        self.min_size = max(2 ** len(self.config.depth.widths), POSE_MIN_SIZE)

    def flow_batch(self, cur: np.ndarray, nxt: np.ndarray, K: np.ndarray) -> np.ndarray:
        """cur, nxt: ``(B, H, W, 3)`` uint8 RGB, K: ``(B, 3, 3)`` at that size -> ``(B, H, W, 2)``
        float32 rigid flow t -> t+1 in pixels (channel 0 = u), clipped to +-:data:`LIMIT_PX`."""
        return self._flows(cur, K, nxt=nxt)[0]

    def flow_batch_both(self, prev: np.ndarray, cur: np.ndarray, nxt: np.ndarray,
                        K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`flow_batch`, and the rigid flow t -> t-1 of the same depth: ``(forward, backward)``."""
        forward, backward = self._flows(cur, K, nxt=nxt, prev=prev)
        return forward, backward

    def _flows(self, cur: np.ndarray, K: np.ndarray, nxt: np.ndarray | None = None,
               prev: np.ndarray | None = None) -> list[np.ndarray]:
        """One DepthNet pass on ``cur``; the rigid flow to ``nxt`` then to ``prev``, each one given."""
        others = [a for a in (nxt, prev) if a is not None]
        if any(a.shape != cur.shape for a in others) or cur.ndim != 4 or cur.shape[-1] != 3 or \
                K.shape != (cur.shape[0], 3, 3):
            raise ValueError(f"expected (B, H, W, 3) frames of one shape and (B, 3, 3) K, got "
                             f"{[cur.shape, *(a.shape for a in others)]} and {K.shape}")

        def tensor(a: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(np.ascontiguousarray(a)).to(self.device).permute(0, 3, 1, 2).float().div_(255.0)

        t = tensor(cur)
        Kt = torch.as_tensor(np.asarray(K, np.float32), device=self.device)
        out = []
        with torch.inference_mode():
            _, depth = disp_to_depth(self.depth(t)[0], self.config.min_depth, self.config.max_depth)
            poses = []
            if nxt is not None:
                poses.append(pose_vec_to_mat(self.pose(torch.cat((t, tensor(nxt)), dim=1))))
            if prev is not None:
                poses.append(invert_pose(pose_vec_to_mat(self.pose(torch.cat((tensor(prev), t), dim=1)))))
            for T in poses:
                flow = flow_from_depth_pose(depth, T, Kt).clamp_(-LIMIT_PX, LIMIT_PX)
                out.append(np.ascontiguousarray(flow.permute(0, 2, 3, 1).float().cpu().numpy()))
        return out

    def flow_many(self, samples: Iterable[Mapping[str, Any]], batch_size: int = 8) -> dict[str, np.ndarray]:
        """``{key: (H, W, 2) float32}`` for samples with ``key``, ``cur``, ``next`` ((H, W, 3) uint8
        RGB) and ``K`` (3, 3), ``batch_size`` consecutive samples of one size at a time."""
        out: dict[str, np.ndarray] = {}
        for batch in frame_batches(samples, batch_size, self.check_sample):
            out.update(zip((str(s["key"]) for s in batch), self.flow_samples(batch)))
        return out

    def flow_many_both(self, samples: Iterable[Mapping[str, Any]],
                       batch_size: int = 8) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """As :meth:`flow_many` for samples that also carry ``prev``: ``({key: t -> t+1}, {key: t -> t-1})``."""
        forward: dict[str, np.ndarray] = {}
        backward: dict[str, np.ndarray] = {}
        for batch in frame_batches(samples, batch_size, self.check_sample_both):
            keys = [str(s["key"]) for s in batch]
            f, b = self.flow_samples_both(batch)
            forward.update(zip(keys, f))
            backward.update(zip(keys, b))
        return forward, backward

    def check_sample(self, sample: Mapping[str, Any]) -> None:
        """UserError unless ``cur``/``next`` are (H, W, 3) uint8 frames of one size this checkpoint's
        nets take and ``K`` is a finite (3, 3) matrix."""
        key = str(sample["key"])
        check_frames(sample["cur"], sample["next"], key, self.min_size, self.path)
        K = np.asarray(sample.get("K"))
        if K.shape != (3, 3) or not np.isfinite(K).all():
            raise UserError(f"sample {key!r}: K must be a finite (3, 3) matrix, got shape {K.shape}")

    def check_sample_both(self, sample: Mapping[str, Any]) -> None:
        """:meth:`check_sample`, and ``prev`` too."""
        self.check_sample(sample)
        check_frames(sample["cur"], sample["prev"], str(sample["key"]), self.min_size, self.path)

    def flow_samples(self, batch: Sequence[Mapping[str, Any]]) -> np.ndarray:
        """``(B, H, W, 2)`` float32 rigid flows of checked samples of one size (``cur``, ``next``, ``K``)."""
        return self.flow_batch(*_stack(batch, ("cur", "next", "K")))

    def flow_samples_both(self, batch: Sequence[Mapping[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
        """``(forward, backward)`` rigid flows of checked samples with ``prev`` as well."""
        return self.flow_batch_both(*_stack(batch, ("prev", "cur", "next", "K")))


def _stack(batch: Sequence[Mapping[str, Any]], fields: Sequence[str]) -> list[np.ndarray]:
    return [np.stack([np.asarray(s[f]) for s in batch]) for f in fields]


def flow_and_rigid(samples: Iterable[Mapping[str, Any]], flow: CheckpointFlow, rigid: RigidFlow,
                   batch_size: int = 8, backward: bool = False) -> dict[str, dict[str, np.ndarray]]:
    """One pass over the samples (each decoded once): ``{"flow": {key: FlowNet flow}, "rigid": {key:
    rigid flow}}``, both ``(H, W, 2)`` float32 px t -> t+1; ``backward``: also ``"back"`` and
    ``"rigid_back"``, the same t -> t-1 (the FlowNet on (t, t-1); one DepthNet pass for both rigid flows)."""
    out: dict[str, dict[str, np.ndarray]] = {name: {} for name in
                                              ("flow", "rigid", *(("back", "rigid_back") if backward else ()))}

    def check(s: Mapping[str, Any]) -> None:
        flow.check_sample(s)
        (rigid.check_sample_both if backward else rigid.check_sample)(s)

    for batch in frame_batches(samples, batch_size, check):
        keys = [str(s["key"]) for s in batch]
        out["flow"].update(zip(keys, flow.flow_samples(batch)))
        if backward:
            forward, back = rigid.flow_samples_both(batch)
            out["rigid_back"].update(zip(keys, back))
            out["back"].update(zip(keys, flow.flow_samples([{**s, "next": s["prev"]} for s in batch])))
        else:
            forward = rigid.flow_samples(batch)
        out["rigid"].update(zip(keys, forward))
    return out
