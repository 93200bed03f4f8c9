"""Losses: SSIM, the paper's photometric and flow-synthesis losses, smoothness, monodepth2 terms,
region batching and the gradient routing of the joint objective."""

from jdof_pipe.losses.baseline import md2_reprojection_error, md2_scale_loss, min_reprojection_loss
from jdof_pipe.losses.flow_loss import epe_map, flow_epe_loss, multiscale_flow_loss, synthesize_flow
from jdof_pipe.losses.photometric import (ALPHA, flow_photometric_loss, masked_mean, photometric_error,
                                          region_photometric_loss)
from jdof_pipe.losses.regions import (RegionBatch, build_region_batch, composite, masks_from_labels,
                                      sum_over_regions)
from jdof_pipe.losses.routing import JointLossConfig, Objectives, joint_objectives
from jdof_pipe.losses.smoothness import disparity_smoothness, edge_aware_smoothness
from jdof_pipe.losses.ssim import ssim

__all__ = [
    "ALPHA", "JointLossConfig", "Objectives", "RegionBatch", "build_region_batch", "composite",
    "disparity_smoothness", "edge_aware_smoothness", "epe_map", "flow_epe_loss",
    "flow_photometric_loss", "joint_objectives", "masked_mean", "masks_from_labels",
    "md2_reprojection_error", "md2_scale_loss", "min_reprojection_loss", "multiscale_flow_loss",
    "photometric_error", "region_photometric_loss", "ssim", "sum_over_regions", "synthesize_flow",
]
