"""Which frames a depth-GT protocol evaluates, and where each one's image and GT live.

Protocols (DESIGN §4; monodepth2's ``export_gt_depth.py`` splits):

* ``eigen``: a KITTI-raw-layout root (KITTI raw or the synthetic world) + a split file; the GT is
  the velodyne scan ``<drive>/velodyne_points/data/%010d.bin`` projected with the date's calib.
* ``benchmark`` / ``annotated`` (the same GT; ``eigen_benchmark`` in monodepth2): the annotated
  depth PNG ``<drive_folder>/proj_depth/groundtruth/image_0c/%010d.png`` under the annotated root
  (a ``kitti_depth`` dataset, or the KITTI-raw-layout root itself, at ``<root>`` or ``<root>/<date>``,
  which is where the synthetic world keeps its dense GT).
* ``depth_selection``: KITTI depth-selection ``<root>/<subset>/`` (image + groundtruth_depth).

The synthetic world also has object ids ``<drive>/gt/obj/%010d.png`` and ``gt/objects.json``
(a ``moving`` flag per id): those give each frame's dynamic-pixel mask.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from jdof_pipe.data.kitti import find_annotated_depth, list_depth_selection, velodyne_path
from jdof_pipe.data.kitti_raw import cam_for_side, drive_dir, find_image
from jdof_pipe.data.splits import SplitEntry
from jdof_pipe.data.triplet import Skipped, kitti_key, sanitize_key
from jdof_pipe.errors import UserError


@dataclass(frozen=True)
class GTFrame:
    """One evaluation frame: ``image`` (RGB frame t), ``source`` (velodyne .bin or depth PNG),
    ``calib_dir`` (eigen: ``<root>/<date>``), ``obj`` / ``objects`` (synthetic object ids and
    their ``objects.json``, or None)."""

    key: str
    drive: str
    frame: int
    side: str
    image: str
    source: str
    calib_dir: str | None = None
    obj: str | None = None
    objects: str | None = None

    @property
    def cam(self) -> int:
        return cam_for_side(self.side)


def _objects(drive: Path, frame: int, side: str) -> tuple[str | None, str | None]:
    obj = drive / "gt" / "obj" / f"{frame:010d}.png"
    objects = drive / "gt" / "objects.json"
    if side == "l" and obj.is_file() and objects.is_file():
        return str(obj), str(objects)
    return None, None


def _annotated(roots: list[Path], e: SplitEntry) -> Path | None:
    for root in roots:
        for base in (root, root / e.date):
            path = find_annotated_depth(base, e.folder, e.frame, e.side)
            if path is not None:
                return path
    return None


def kitti_gt_frames(protocol: str, root: Path, entries: list[SplitEntry], gt_root: Path | None = None
                    ) -> tuple[list[GTFrame], list[Skipped]]:
    """Frames of a split on a KITTI-raw-layout ``root`` (eigen, benchmark / annotated), in split order.

    A frame whose image or GT is missing, or repeating an earlier entry, is returned in the
    skipped list with the reason; a missing date or drive folder is a UserError.
    """
    if protocol not in ("eigen", "benchmark", "annotated"):
        raise UserError(f"protocol {protocol!r} does not read a KITTI raw split")
    frames: list[GTFrame] = []
    skipped: list[Skipped] = []
    seen: set[str] = set()
    for e in entries:
        key = kitti_key(e)
        if key in seen:
            skipped.append(Skipped(key, "duplicate of an earlier split entry"))
            continue
        seen.add(key)
        drive = drive_dir(root, e.folder)
        image = find_image(drive, e.frame, e.side)
        if image is None:
            skipped.append(Skipped(key, f"no image_0{cam_for_side(e.side)}/data/{e.frame:010d}.png or .jpg in {drive}"))
            continue
        if protocol == "eigen":
            source: Path | None = velodyne_path(root, e.folder, e.frame)
            assert source is not None
            if not source.is_file():
                skipped.append(Skipped(key, f"{source}: velodyne scan not found"))
                continue
        else:
            source = _annotated([gt_root] if gt_root else [root], e)
            if source is None:
                skipped.append(Skipped(key, f"no annotated depth {e.drive}/proj_depth/groundtruth/"
                                            f"image_0{cam_for_side(e.side)}/{e.frame:010d}.png under "
                                            f"{gt_root or root}"))
                continue
        obj, objects = _objects(drive, e.frame, e.side)
        frames.append(GTFrame(key, e.drive, e.frame, e.side, str(image), str(source),
                              str(root / e.date) if protocol == "eigen" else None, obj, objects))
    return frames, skipped


def selection_gt_frames(root: Path, subset: str) -> tuple[list[GTFrame], list[Skipped]]:
    """KITTI depth-selection frames of ``<root>/<subset>`` (sorted by name); no GT -> skipped."""
    frames: list[GTFrame] = []
    skipped: list[Skipped] = []
    for s in list_depth_selection(root, subset):
        side = "l" if s.cam == 2 else "r"
        key = sanitize_key(f"{s.drive}_{s.frame:010d}_{side}")
        if s.depth is None:
            skipped.append(Skipped(key, f"{s.image}: no groundtruth_depth file"))
            continue
        frames.append(GTFrame(key, s.drive, s.frame, side, str(s.image), str(s.depth)))
    return frames, skipped
