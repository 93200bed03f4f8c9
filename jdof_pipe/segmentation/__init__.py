"""Optical-flow-based motion segmentation (the paper's step 1; DESIGN section 1, item 1).

``segment_motion(flow) -> labels`` and ``region_stats(labels, flow) -> rows`` are the public entry
points; the modules hold one step each (smooth, edges, regions/fill, residual, hybrid; scale: the
paper's pixel sizes at other resolutions). Scoring against the synthetic world's exact ground
truth: evaluate (which cars, IoU, static kept), gt_motion, synth_frames, synth_score.
"""

from jdof_pipe.segmentation.segment import effective_min_area, segment_motion
from jdof_pipe.segmentation.stats import region_stats

__all__ = ["effective_min_area", "region_stats", "segment_motion"]
