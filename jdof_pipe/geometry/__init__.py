"""Camera geometry: projection, poses, rigid flow and warping (DESIGN §4 conventions)."""

from jdof_pipe.geometry.camera import backproject, pixel_grid, project, scale_intrinsics, transform_points
from jdof_pipe.geometry.flow import flow_from_depth_pose, project_depth, resize_flow
from jdof_pipe.geometry.pose import axis_angle_to_matrix, invert_pose, pose_vec_to_mat
from jdof_pipe.geometry.warp import sample_at, warp_by_depth_pose, warp_by_flow

__all__ = [
    "axis_angle_to_matrix", "backproject", "flow_from_depth_pose", "invert_pose", "pixel_grid",
    "pose_vec_to_mat", "project", "project_depth", "resize_flow", "sample_at", "scale_intrinsics",
    "transform_points", "warp_by_depth_pose", "warp_by_flow",
]
