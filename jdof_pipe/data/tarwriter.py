"""A deterministic, webdataset-compatible tar writer for triplet shards.

Every member is a regular file with fixed metadata (mtime 0, uid/gid 0, empty user/group names,
mode 0644) in plain USTAR format, and a sample's members are written together in the order of
:func:`jdof_pipe.data.shardfmt.member_exts`. So the same samples in the same order give a
byte-identical tar on any machine (given the same OpenCV JPEG encoder).

Atomicity: with ``atomic=True`` (the default) the shard is written under a temporary name next to
``path`` and renamed into place (fsync + rename) only when complete; a crash never leaves a file
under the final name. A stage writing into a :class:`jdof_pipe.stage.PartWriter` path may pass
``atomic=False``: the runner already stages and commits the part's files.
"""

from __future__ import annotations

import io
import tarfile
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Iterable

from jdof_pipe.atomic import commit, temp_path
from jdof_pipe.data.shardfmt import TripletSample, encode_sample, member_exts
from jdof_pipe.errors import UserError

MTIME = 0
MODE = 0o644


@dataclass
class ShardInfo:
    """What was written: the shard path, its sample count and keys in order."""

    path: Path
    count: int = 0
    keys: list[str] = field(default_factory=list)


def _tarinfo(name: str, size: int) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.size = size
    info.mtime = MTIME
    info.mode = MODE
    info.uid = info.gid = 0
    info.uname = info.gname = ""
    info.type = tarfile.REGTYPE
    return info


class ShardWriter:
    """Write samples one at a time: ``with ShardWriter(path) as w: w.add(triplet)``.

    ``image_format`` is ``"jpg"`` (quality ``jpeg_quality``) or ``"png"``. Duplicate keys in one
    shard raise :class:`UserError`. Leaving the ``with`` block by an exception discards the shard.
    """

    def __init__(
        self, path: str | Path, image_format: str = "jpg", jpeg_quality: int = 95, atomic: bool = True
    ) -> None:
        member_exts(image_format)  # validates the format early
        self.path = Path(path)
        self.image_format = image_format
        self.jpeg_quality = jpeg_quality
        self.atomic = atomic
        self.info = ShardInfo(self.path)
        self._seen: set[str] = set()
        self._target = temp_path(self.path) if atomic else self.path
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self._target, "wb")
        self._tar = tarfile.open(fileobj=self._file, mode="w", format=tarfile.USTAR_FORMAT)

    def add(self, sample: TripletSample) -> None:
        """Encode and append one sample."""
        members = encode_sample(sample, self.image_format, self.jpeg_quality)
        if sample.key in self._seen:
            raise UserError(f"{self.path}: duplicate sample key {sample.key!r} in one shard")
        self._seen.add(sample.key)
        for name, data in members:
            self._tar.addfile(_tarinfo(name, len(data)), io.BytesIO(data))
        self.info.count += 1
        self.info.keys.append(sample.key)

    def close(self) -> ShardInfo:
        """Finish the archive and (when atomic) rename it into place."""
        self._tar.close()
        self._file.close()
        if self.atomic:
            commit(self._target, self.path)
        return self.info

    def abort(self) -> None:
        """Discard a partly written shard."""
        self._tar.close()
        self._file.close()
        self._target.unlink(missing_ok=True)

    def __enter__(self) -> "ShardWriter":
        return self

    def __exit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        if et is None:
            self.close()
        else:
            self.abort()


def write_shard(
    path: str | Path,
    samples: Iterable[TripletSample | tuple],
    image_format: str = "jpg",
    jpeg_quality: int = 95,
    atomic: bool = True,
) -> ShardInfo:
    """Write ``samples`` to the tar ``path``; each is a :class:`TripletSample` or the tuple
    ``(key, prev, cur, next, K, meta)`` with frames (H, W, 3) uint8 RGB and K (3, 3).

    Returns the :class:`ShardInfo` (count and keys: the shard stage records the count, which the
    reader needs). ``samples`` is consumed lazily, one sample in memory at a time.
    """
    with ShardWriter(path, image_format, jpeg_quality, atomic) as w:
        for s in samples:
            w.add(s if isinstance(s, TripletSample) else TripletSample(*s))
    return w.info
