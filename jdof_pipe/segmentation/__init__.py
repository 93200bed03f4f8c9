"""Optical-flow-based motion segmentation (the paper's step 1; DESIGN section 1, item 1).

``segment_motion(flow) -> labels`` and ``region_stats(labels, flow) -> rows`` are the public entry
points; the modules hold one step each (smooth, edges, regions/fill, residual, hybrid; scale: the
paper's pixel sizes at other resolutions). Against the synthetic world's exact ground truth:
gt_motion and synth_frames (its flow and object maps), sample_gt and quality (the segment stage's
mask recall / precision); the benchmark's per-car scoring is ``benchmarks/seg_score.py``.
"""

from jdof_pipe.segmentation.segment import effective_min_area, segment_motion
from jdof_pipe.segmentation.stats import region_stats

__all__ = ["effective_min_area", "region_stats", "segment_motion"]
