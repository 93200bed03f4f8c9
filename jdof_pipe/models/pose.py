"""PoseNet: VGG-16 encoder on two stacked frames + a pose head (axis-angle, translation)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import torch
import torch.nn as nn
from torch import Tensor

from jdof_pipe.errors import UserError
from jdof_pipe.models.blocks import he_init
from jdof_pipe.models.vgg import VGG16_WIDTHS, VGG16Features

_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


class PoseNet(nn.Module):
    """``forward(pair (B, 6, H, W))`` = [source frame, other frame] in [0, 1] -> ``(B, 6)``:
    axis-angle (3) then translation (3) of the transform from the first frame's camera to the
    second's (``jdof_pipe.geometry.pose_vec_to_mat`` turns it into T).

    Each frame is ImageNet-normalised inside the net. The head (monodepth2's pose decoder shape:
    1x1 squeeze, two 3x3 convs, 1x1 to 6, spatial mean) is scaled by 0.01 so initial poses are small.
    """

    def __init__(self, widths: Sequence[int] = VGG16_WIDTHS, head_width: int = 256) -> None:
        super().__init__()
        self.encoder = VGG16Features(6, widths)
        c = self.encoder.out_channels
        self.head = nn.Sequential(
            he_init(nn.Conv2d(c, head_width, 1)), nn.ReLU(inplace=True),
            he_init(nn.Conv2d(head_width, head_width, 3, padding=1)), nn.ReLU(inplace=True),
            he_init(nn.Conv2d(head_width, head_width, 3, padding=1)), nn.ReLU(inplace=True),
            nn.Conv2d(head_width, 6, 1),
        )
        self.register_buffer("mean", torch.tensor(_IMAGENET_MEAN * 2).view(1, 6, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_IMAGENET_STD * 2).view(1, 6, 1, 1), persistent=False)

    def forward(self, pair: Tensor) -> Tensor:
        feats = self.encoder((pair - self.mean) / self.std)
        return 0.01 * self.head(feats).mean(dim=(2, 3))


def load_imagenet_vgg16(posenet: PoseNet, path: str | Path) -> int:
    """Initialise ``posenet.encoder`` from a local torchvision ``vgg16-*.pth``; returns tensors loaded.

    ``features.*`` entries load by name (``classifier.*`` is ignored). The first conv's 3-channel
    kernel is copied to both frames' halves and halved, so two equal frames give ImageNet's response.
    A missing, unreadable or mismatched checkpoint raises :class:`UserError` naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: VGG-16 checkpoint not found")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the user's input
        raise UserError(f"{path}: not a readable torch checkpoint ({exc})") from exc
    if not isinstance(ckpt, dict) or not all(isinstance(v, torch.Tensor) for v in ckpt.values()):
        raise UserError(f"{path}: expected a state_dict of tensors (torchvision vgg16-*.pth)")
    target = posenet.encoder.state_dict()
    extra = sorted(k for k in ckpt if k.startswith("features.") and k not in target)
    if extra:
        raise UserError(f"{path}: not a VGG-16 features checkpoint, unexpected key {extra[0]!r}")
    first = "features.0.weight"
    new: dict[str, Tensor] = {}
    for key, ref in target.items():
        if key not in ckpt:
            raise UserError(f"{path}: missing key {key!r} (not a torchvision VGG-16 checkpoint?)")
        value = ckpt[key]
        if key == first and value.dim() == 4 and ref.shape[1] == 2 * value.shape[1]:
            value = torch.cat((value, value), dim=1) / 2.0
        if value.shape != ref.shape:
            raise UserError(f"{path}: {key!r} has shape {tuple(value.shape)}, the PoseNet expects "
                            f"{tuple(ref.shape)} (paper widths are needed for ImageNet weights)")
        new[key] = value.to(ref.dtype)
    posenet.encoder.load_state_dict(new)
    return len(new)
