"""The networks: DepthNet and FlowNet (U-Nets), PoseNet (VGG-16), their configs and joint forward."""

from jdof_pipe.models.config import PRESETS, ModelConfig, PoseConfig, UNetConfig
from jdof_pipe.models.depth import DepthNet, disp_to_depth
from jdof_pipe.models.flow import FlowNet
from jdof_pipe.models.joint import JointNets, JointOutputs, count_parameters, joint_forward
from jdof_pipe.models.pose import PoseNet, load_imagenet_vgg16
from jdof_pipe.models.unet import UNet
from jdof_pipe.models.vgg import VGG16Features

__all__ = [
    "PRESETS", "DepthNet", "FlowNet", "JointNets", "JointOutputs", "ModelConfig", "PoseConfig",
    "PoseNet", "UNet", "UNetConfig", "VGG16Features", "count_parameters", "disp_to_depth",
    "joint_forward", "load_imagenet_vgg16",
]
