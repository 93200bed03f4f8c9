"""Preliminary optical flow for motion segmentation: OpenCV DIS (cold start) or a FlowNet checkpoint."""

# the flow a training's mask refresh segments (train param refresh_flow, jdof_pipe.train.refresh):
# the current FlowNet's, or DIS's (with the flow stage's settings; rigid mode only)
REFRESH_FLOWS = ("flownet", "dis")
