"""Evaluation metrics and protocols: depth (Eigen / benchmark) and KITTI optical flow."""

from jdof_pipe.metrics.checks import MetricInputError
from jdof_pipe.metrics.depth import DEPTH_KEYS, HIGHER_IS_BETTER, depth_errors, mean_errors
from jdof_pipe.metrics.flow import end_point_error, flow_errors, is_outlier, pool_flow_errors
from jdof_pipe.metrics.protocols import (
    GARG_CROP, PreparedFrame, benchmark_frame_errors, eigen_frame_errors, garg_crop_mask,
    prediction_at_gt_size, prepare_frame, split_static_dynamic,
)

__all__ = [
    "DEPTH_KEYS", "HIGHER_IS_BETTER", "GARG_CROP", "MetricInputError", "PreparedFrame", "benchmark_frame_errors",
    "depth_errors", "eigen_frame_errors", "end_point_error", "flow_errors", "garg_crop_mask",
    "is_outlier", "mean_errors", "pool_flow_errors", "prediction_at_gt_size", "prepare_frame",
    "split_static_dynamic",
]
