"""Preliminary optical flow for motion segmentation: OpenCV DIS (cold start) or a FlowNet checkpoint."""
