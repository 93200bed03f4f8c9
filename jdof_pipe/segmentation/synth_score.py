"""Score ``segment_motion`` on a whole synthetic world: per flow source and mode, every car and frame.

Used by ``benchmarks/segment_iou.py`` (the table in the issue's closing note) and by
``tests/test_segmentation_synth.py``. See :mod:`.evaluate` for which cars are scored and how.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jdof_pipe.segmentation.evaluate import MIN_MOTION_PX, STATIC_TARGET, CarScore, score_cars, static_kept
from jdof_pipe.segmentation.gt_motion import independent_motion
from jdof_pipe.segmentation.segment import segment_motion
from jdof_pipe.segmentation.synth_frames import SynthFrame, synth_frames

FlowSource = Callable[[SynthFrame], np.ndarray]


@dataclass
class Tally:
    """All scores of one (flow source, mode): ``cars`` as ``(kind, CarScore)``, ``kept`` per frame."""

    cars: list[tuple[str, CarScore]] = field(default_factory=list)
    kept: list[float] = field(default_factory=list)

    def ious(self, qualifying: bool = True, kind: str | None = None) -> np.ndarray:
        """IoUs of the qualifying (or all visible moving) cars, optionally of one kind only."""
        return np.array([c.iou for k, c in self.cars
                         if (c.qualifies or not qualifying) and (kind is None or k == kind)], np.float64)

    def summary(self) -> dict[str, float]:
        """``qualifying``, ``all`` (car counts), ``mean_iou``, ``hit_rate`` (IoU >= 0.6) over the
        qualifying cars, ``mean_iou_all``, ``kept`` (mean static-kept fraction over frames) and
        ``kept_frames`` (share of frames with at least :data:`.evaluate.STATIC_TARGET`)."""
        q, a, k = self.ious(True), self.ious(False), np.array(self.kept)
        nan = float("nan")
        return {"qualifying": len(q), "all": len(a),
                "mean_iou": float(q.mean()) if q.size else nan,
                "hit_rate": float((q >= 0.6).mean()) if q.size else nan,
                "mean_iou_all": float(a.mean()) if a.size else nan,
                "kept": float(k.mean()) if k.size else nan,
                "kept_frames": float((k >= STATIC_TARGET).mean()) if k.size else nan}


def score_world(root: Path, sources: Mapping[str, FlowSource], modes: Mapping[str, Mapping[str, Any]],
                min_area: float | None = None, min_motion: float = MIN_MOTION_PX,
                drives: int | None = None) -> dict[tuple[str, str], Tally]:
    """Segment every frame of the world at ``root`` with every flow source and mode and score it.

    sources: name -> ``frame -> (H, W, 2)`` flow; modes: name -> ``segment_motion`` keyword
    arguments (must include ``mode``; ``K=True`` passes the frame's GT intrinsics). min_area: px at
    352 x 1216 (None = 3000), used by both the segmentation and the scoring.
    """
    out: dict[tuple[str, str], Tally] = {}
    for frame in synth_frames(root, drives):
        motion = independent_motion(frame.flow, frame.depth, frame.T, frame.K)
        for src, get_flow in sources.items():
            flow = get_flow(frame)
            for name, kw in modes.items():
                kw = dict(kw)
                if kw.pop("K", False):
                    kw["K"] = frame.K
                labels = segment_motion(flow, min_area=min_area, **kw)
                tally = out.setdefault((src, name), Tally())
                tally.cars += [(frame.kinds.get(c.oid, "?"), c) for c in
                               score_cars(labels, frame.obj, frame.moving, motion, frame.valid, min_area, min_motion)]
                tally.kept.append(static_kept(labels, frame.obj, frame.moving))
    return out
