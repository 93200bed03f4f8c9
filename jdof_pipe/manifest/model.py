"""The validated, resolved manifest as plain dataclasses (picklable; no behaviour of its own)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: Dataset formats a manifest may name. ``synth`` is built by the ``synth`` stage (no ``root``).
DATASET_FORMATS = ("synth", "kitti_raw", "kitti_flow2015", "kitti_depth", "kitti_depth_selection", "cityscapes")


@dataclass(frozen=True)
class DatasetSpec:
    """One entry of ``datasets:``. ``root`` is absolute, or None for ``format: synth``. For a dataset
    in object storage ``url`` is its ``root:`` URL and ``root`` the local mirror the stages read
    (:func:`jdof_pipe.data.remote_dataset.local_root` fills it)."""

    name: str
    format: str
    root: Path | None
    url: str | None = None

    @property
    def location(self) -> str | None:
        """What the dataset's cache keys record: its URL, or its folder."""
        return self.url or (str(self.root) if self.root else None)


@dataclass
class Manifest:
    """A loaded manifest. Paths are absolute (relative ones resolve against the manifest's folder).

    ``stage_params[stage]`` holds the manifest's overrides only; defaults live in the stage
    declarations and are merged by :func:`jdof_pipe.resolve.resolve_params`.
    """

    path: Path
    name: str
    seed: int
    deterministic: bool
    cache_root: Path
    workers: int | None
    datasets: dict[str, DatasetSpec] = field(default_factory=dict)
    splits: dict[str, Path] = field(default_factory=dict)
    stage_params: dict[str, dict[str, Any]] = field(default_factory=dict)
    stage_resources: dict[str, dict[str, Any]] = field(default_factory=dict)
    lines: dict[tuple[str, ...], int] = field(default_factory=dict, repr=False)
    cache_url: str | None = None  # a remote cache (cache_root is then its local mirror)

    @property
    def stages(self) -> list[str]:
        """Stage names listed under ``stages:``, in file order."""
        return list(self.stage_params)

    def where(self, *keys: str) -> str:
        """``file:line`` of a key path, for error messages."""
        line = self.lines.get(tuple(keys))
        return f"{self.path}:{line}" if line else str(self.path)
