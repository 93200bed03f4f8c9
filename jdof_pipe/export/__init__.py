"""Export a train checkpoint's DepthNet and FlowNet (ONNX or TorchScript) and run the exported
models (``jdof-pipe export``; ``jdof-pipe predict --checkpoint DIR``)."""
