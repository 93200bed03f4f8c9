"""Resolve a manifest dataset + split to triplets, whatever the dataset's format.

* ``kitti_raw`` (and ``synth``, which writes the KITTI raw layout): a monodepth2-format split file,
  either a manifest ``splits:`` name or, for ``synth``, a split the synth stage wrote
  (``<root>/splits/<split>``);
* ``cityscapes``: the split is a Cityscapes split folder name (``train``, ``val``, ...).
"""

from __future__ import annotations

import functools
from pathlib import Path

from jdof_pipe.data.cityscapes import enumerate_cityscapes_triplets
from jdof_pipe.data.splits import parse_split_file
from jdof_pipe.data.triplet import Skipped, Triplet, enumerate_kitti_triplets
from jdof_pipe.errors import UserError
from jdof_pipe.manifest.model import DatasetSpec, Manifest

TRIPLET_FORMATS = ("synth", "kitti_raw", "cityscapes")


def dataset_spec(manifest: Manifest, name: str) -> DatasetSpec:
    if name not in manifest.datasets:
        known = ", ".join(manifest.datasets) or "none"
        raise UserError(f"{manifest.path}: dataset {name!r} is not defined under datasets: (defined: {known})")
    spec = manifest.datasets[name]
    if spec.format not in TRIPLET_FORMATS:
        raise UserError(f"{manifest.path}: dataset {name!r} has format {spec.format}; triplets need one of "
                        f"{', '.join(TRIPLET_FORMATS)}")
    return spec


def split_file(manifest: Manifest, spec: DatasetSpec, split: str, root: Path) -> Path:
    """The split file for a KITTI-layout dataset (manifest ``splits:`` first, then the synth root)."""
    if split in manifest.splits:
        return manifest.splits[split]
    if spec.format == "synth":
        path = root / "splits" / split
        if ".." in Path(split).parts or not path.is_file():
            raise UserError(f"split {split!r}: not in the manifest's splits: and no {path}")
        return path
    raise UserError(f"{manifest.path}: split {split!r} is not defined under splits:")


@functools.lru_cache(maxsize=8)
def _kitti(root: Path, split_path: Path, width: int, height: int, stride: int, mtime: float):
    return enumerate_kitti_triplets(root, parse_split_file(split_path), width, height, stride)


def enumerate_triplets(manifest: Manifest, spec: DatasetSpec, root: Path, split: str, width: int, height: int,
                       stride: int = 1) -> tuple[list[Triplet], list[Skipped]]:
    """Triplets in a deterministic order (split-file order; Cityscapes: sorted snippets)."""
    if spec.format == "cityscapes":
        return enumerate_cityscapes_triplets(root, split, width, height, stride)
    path = split_file(manifest, spec, split, root)
    return _kitti(Path(root), path, width, height, stride, path.stat().st_mtime)
