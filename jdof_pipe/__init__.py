"""jdof-pipe: joint self-supervised depth and optical flow towards dynamic objects, as a cached pipeline."""

__version__ = "0.1.0"
