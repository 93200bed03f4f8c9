"""KITTI in one import: calib files, velodyne GT depth, the 16-bit PNGs, raw layout and triplets.

The definitions live in ``calib``, ``velodyne``, ``kitti_png``, ``kitti_raw``, ``splits``,
``triplet``, ``kitti_flow`` and ``kitti_depth``; this module only re-exports them (DESIGN §3).
"""

from jdof_pipe.data.calib import read_calib_file, scale_intrinsics
from jdof_pipe.data.kitti_depth import find_annotated_depth, list_depth_selection
from jdof_pipe.data.kitti_flow import FlowSample, list_flow2015_samples
from jdof_pipe.data.kitti_png import read_depth_png, read_flow_png, write_depth_png, write_flow_png
from jdof_pipe.data.kitti_raw import image_path, kitti_intrinsics, velodyne_path
from jdof_pipe.data.splits import SplitEntry, parse_split_file
from jdof_pipe.data.triplet import Triplet, enumerate_kitti_triplets, sanitize_key
from jdof_pipe.data.velodyne import generate_depth_map, load_velodyne_points

__all__ = [
    "FlowSample", "SplitEntry", "Triplet", "enumerate_kitti_triplets", "find_annotated_depth",
    "generate_depth_map", "image_path", "kitti_intrinsics", "list_depth_selection",
    "list_flow2015_samples", "load_velodyne_points", "parse_split_file", "read_calib_file",
    "read_depth_png", "read_flow_png", "sanitize_key", "scale_intrinsics", "velodyne_path",
    "write_depth_png", "write_flow_png",
]
