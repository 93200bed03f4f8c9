"""Split files in monodepth2's format: one ``<date>/<drive_folder> <frame> l|r`` per line.

``2011_09_26/2011_09_26_drive_0013_sync 0000000005 l`` (Eigen) and ``... 5 l`` (Eigen benchmark)
are the same entry. Blank lines are ignored; any other malformed line is a UserError naming the
file and the line number, and so is a split with no entries.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from jdof_pipe.atomic import write_text
from jdof_pipe.errors import UserError

SIDES = ("l", "r")
_NAME = re.compile(r"[A-Za-z0-9_.-]+")


@dataclass(frozen=True)
class SplitEntry:
    """One split line: ``folder`` is ``<date>/<drive_folder>`` relative to the dataset root."""

    folder: str
    frame: int
    side: str

    @property
    def date(self) -> str:
        return self.folder.split("/")[0]

    @property
    def drive(self) -> str:
        return self.folder.split("/")[-1]

    def line(self) -> str:
        return f"{self.folder} {self.frame:010d} {self.side}"


def _safe_folder(folder: str) -> bool:
    parts = folder.split("/")
    return len(parts) == 2 and all(_NAME.fullmatch(p) and p not in (".", "..") for p in parts)


def parse_split_line(line: str, where: str, quote: bool = True) -> SplitEntry:
    """One non-blank line -> :class:`SplitEntry`; ``where`` (``file:line``) names it in errors.
    ``quote: False`` keeps the line's text out of the message (the first line of a file that may not
    be a split file at all: its content is not echoed back)."""
    fields = line.split()
    if len(fields) != 3:
        got = f", got {line.strip()[:80]!r}" if quote else " (is this a split file?)"
        raise UserError(f"{where}: expected '<date>/<drive> <frame> l|r'{got}")
    folder, frame, side = fields
    if not _safe_folder(folder):
        raise UserError(
            f"{where}: folder must be '<date>/<drive_folder>' of [A-Za-z0-9_.-], got {folder!r}"
        )
    if not re.fullmatch(r"[0-9]+", frame):
        raise UserError(f"{where}: frame must be a non-negative integer, got {frame!r}")
    if side not in SIDES:
        raise UserError(f"{where}: side must be 'l' or 'r', got {side!r}")
    return SplitEntry(folder, int(frame), side)


def parse_split_file(path: str | Path) -> list[SplitEntry]:
    """All entries of a split file, in file order."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: split file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise UserError(f"{path}: not a text split file ({exc})") from None
    entries: list[SplitEntry] = []
    for n, line in enumerate(text.splitlines(), start=1):
        if line.strip():
            entries.append(parse_split_line(line, f"{path}:{n}", quote=bool(entries)))
    if not entries:
        raise UserError(f"{path}: split file has no entries")
    return entries


def write_split_file(path: str | Path, entries: list[SplitEntry]) -> None:
    """Write ``entries`` atomically, one ``<folder> %010d <side>`` line each."""
    if not entries:
        raise UserError(f"{path}: refusing to write an empty split")
    write_text(Path(path), "".join(e.line() + "\n" for e in entries))
