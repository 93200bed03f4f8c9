"""TensorBoard events of a training run (train param ``tensorboard``; the extra
``pip install 'jdof-pipe[tensorboard]'``): every loss term, learning rate and throughput figure per
step, the loss probe's terms before and after training, and at each mask refresh a few samples'
frame, depth, flow and motion masks as images. ``flow-pretrain`` logs its loss terms the same way.

Events go to ``<entry>/work/tb`` while the run lasts and to ``<entry>/tb`` once it is complete, so
``tensorboard --logdir <cache>/train`` shows the finished and the running ones. A resumed run purges
the steps after its checkpoint (``purge_step``), so no step is shown twice. The entry holds one file,
``tb/events.out.tfevents.jdof`` (:func:`merge_events`: each attempt's file in the order they were
written; an event file is a sequence of records, so the concatenation is one), under a name that does
not depend on time, host or pid: a rebuilt entry replaces it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from jdof_pipe.errors import UserError

MODES = ("auto", "on", "off")
EVENTS = "tb/events.out.tfevents.jdof"


def available() -> bool:
    try:
        import tensorboard  # noqa: F401
        from torch.utils.tensorboard import SummaryWriter  # noqa: F401
    except ImportError:
        return False
    return True


def wanted(mode: str, where: str) -> bool:
    """Whether to write events: ``auto`` when tensorboard imports, ``on`` (an error without it), ``off``."""
    if mode == "off":
        return False
    if mode == "on" and not available():
        raise UserError(f"{where}: tensorboard: on needs the tensorboard package "
                        "(pip install 'jdof-pipe[tensorboard]'), or set it to auto or off")
    return available()


class TensorBoardLog:
    """A SummaryWriter on ``folder`` that starts (and purges) at ``purge_step``."""

    def __init__(self, folder: Path, purge_step: int = 0) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self.writer = SummaryWriter(str(folder), purge_step=purge_step or None)

    def scalars(self, values: Mapping[str, Any], step: int, prefix: str = "") -> None:
        for k, v in values.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool) and k not in ("epoch", "step"):
                self.writer.add_scalar(prefix + k, float(v), step)

    def images(self, tag: str, panels: Sequence[np.ndarray], step: int) -> None:
        """``panels``: ``(H, W, 3)`` uint8 RGB images of one size, one per sample."""
        if panels:
            self.writer.add_images(tag, np.stack(panels), step, dataformats="NHWC")

    def flush(self) -> None:
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


def refresh_panels(nets: Any, batch: Mapping[str, Any], labels: Sequence[np.ndarray | None], cfg: Any,
                   device: Any) -> dict[str, list[np.ndarray]]:
    """``{frame, depth, flow, masks}``: per sample of a collated CPU ``batch`` (``cur``/``next``
    uint8 ``(B, 3, H, W)``) its frame, the DepthNet's depth and the FlowNet's flow t -> t+1 as colour
    images, and its motion regions (``labels[i]`` ``(H, W)`` uint8, from the refreshed masks) over it."""
    from jdof_pipe.predict import DepthPredictor, FlowPredictor
    from jdof_pipe.viz.depth_color import depth_to_rgb
    from jdof_pipe.viz.flow_color import flow_to_rgb
    from jdof_pipe.viz.overlay import overlay_labels

    cur = [np.ascontiguousarray(f.permute(1, 2, 0).numpy()) for f in batch["cur"]]
    nxt = [np.ascontiguousarray(f.permute(1, 2, 0).numpy()) for f in batch["next"]]
    size = (cur[0].shape[1], cur[0].shape[0])
    disp = DepthPredictor(nets.depth, cfg.models.min_depth, cfg.models.max_depth, size, device)(cur)
    flows = FlowPredictor(nets.flow, size, device)(list(zip(cur, nxt)))
    masks = [overlay_labels(c, lab) if lab is not None else c for c, lab in zip(cur, labels)]
    return {"frame": cur, "depth": [depth_to_rgb(1.0 / np.maximum(d, 1e-6)) for d in disp],
            "flow": [flow_to_rgb(f) for f in flows], "masks": masks}


def log_refresh_images(tb: TensorBoardLog, nets: Any, batch: Mapping[str, Any], segment: Any, cfg: Any,
                       env: Any, step: int, samples: int = 4) -> None:
    """The refresh's images (``refresh/frame``, ``refresh/depth``, ``refresh/flow``, ``refresh/masks``)
    for the first ``samples`` of a probe batch, with the refreshed ``segment`` entry's labels."""
    from jdof_pipe.train.reader import label_lookup

    keys = list(batch["key"])[:samples]
    lookup = label_lookup(segment)
    labels = []
    for k in keys:
        if k not in lookup:
            labels.append(None)
            continue
        with np.load(lookup[k][0], allow_pickle=False) as npz:
            labels.append(npz[lookup[k][1]])
    part = {f: batch[f][:len(keys)] for f in ("cur", "next")}
    panels = refresh_panels(nets, part, labels, cfg, env.device)
    for name, images in panels.items():
        tb.images(f"refresh/{name}", images, step)
    tb.flush()


def merge_events(folder: Path, writer: Any) -> None:
    """Write the event files under ``folder`` (oldest first) as the entry's :data:`EVENTS` file."""
    files = sorted((p for p in folder.glob("*tfevents*") if p.is_file()), key=lambda p: p.stat().st_mtime_ns) \
        if folder.is_dir() else []
    if files:
        with open(writer.path(EVENTS), "wb") as out:
            for f in files:
                out.write(f.read_bytes())
