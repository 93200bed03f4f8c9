"""What a training's mask refresh will segment, decided from params alone.

Torch-free, so the ``train`` stage can check its params at plan time with the same rule
:func:`jdof_pipe.train.refresh.refresh_masks` applies when it runs.
"""

from __future__ import annotations

from jdof_pipe.manifest.model import Manifest

# the flow a refresh segments (train param refresh_flow): the current FlowNet's, or DIS's (with the
# flow stage's settings; rigid mode only)
REFRESH_FLOWS = ("flownet", "dis")


def refresh_is_rigid(mode: str | None, manifest: Manifest) -> bool:
    """Whether a refresh in segment ``mode`` (None: the manifest's segment params' mode) is a rigid one,
    which compares a flow with the rigid flow of the current DepthNet + PoseNet."""
    return (mode or (manifest.stage_params.get("segment") or {}).get("mode")) == "rigid"
