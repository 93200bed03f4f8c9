"""monodepth2 split files: the four real splits, malformed lines, and the write/parse round trip."""

from __future__ import annotations

from pathlib import Path

import pytest

from jdof_pipe.data.splits import SplitEntry, parse_split_file, write_split_file
from jdof_pipe.errors import UserError


def test_real_splits_parse(real_data: Path) -> None:
    splits = real_data / "monodepth2_splits"
    counts = {"eigen/test_files.txt": 697, "eigen_zhou/train_files.txt": 39810,
              "eigen_zhou/val_files.txt": 4424, "eigen_benchmark/test_files.txt": 652}
    parsed = {name: parse_split_file(splits / name) for name in counts}
    for name, n in counts.items():
        assert len(parsed[name]) == n, name
    first = parsed["eigen/test_files.txt"][0]
    assert first == SplitEntry("2011_09_26/2011_09_26_drive_0002_sync", 69, "l")
    assert (first.date, first.drive) == ("2011_09_26", "2011_09_26_drive_0002_sync")
    # the benchmark split writes frames unpadded ("69"); its entries are a subset of Eigen's
    assert set(parsed["eigen_benchmark/test_files.txt"]) <= set(parsed["eigen/test_files.txt"])
    sides = {e.side for e in parsed["eigen_zhou/train_files.txt"]}
    assert sides == {"l", "r"}


@pytest.mark.parametrize("bad", [
    "2011_09_26/2011_09_26_drive_0013_sync 5",
    "2011_09_26/2011_09_26_drive_0013_sync 5 x",
    "2011_09_26/2011_09_26_drive_0013_sync -5 l",
    "2011_09_26/2011_09_26_drive_0013_sync five l",
    "../2011_09_26_drive_0013_sync 5 l",
    "/abs/2011_09_26_drive_0013_sync 5 l",
    "2011_09_26_drive_0013_sync 5 l",
    "2011_09_26/drive 0013 5 l",
])
def test_malformed_line_names_file_and_line(tmp_path: Path, bad: str) -> None:
    path = tmp_path / "split.txt"
    path.write_text(f"2011_09_26/2011_09_26_drive_0013_sync 1 l\n\n{bad}\n")
    with pytest.raises(UserError, match=r"split\.txt:3"):
        parse_split_file(path)


def test_empty_split_and_missing_file_are_user_errors(tmp_path: Path) -> None:
    (tmp_path / "empty.txt").write_text("\n  \n")
    with pytest.raises(UserError, match=r"empty\.txt.*no entries"):
        parse_split_file(tmp_path / "empty.txt")
    with pytest.raises(UserError, match=r"absent\.txt"):
        parse_split_file(tmp_path / "absent.txt")


def test_write_then_parse_round_trip(tmp_path: Path) -> None:
    entries = [SplitEntry("2011_09_26/2011_09_26_drive_0013_sync", 2, "l"),
               SplitEntry("2011_10_03/2011_10_03_drive_0042_sync", 988, "r")]
    write_split_file(tmp_path / "s.txt", entries)
    assert (tmp_path / "s.txt").read_text().splitlines()[0] == "2011_09_26/2011_09_26_drive_0013_sync 0000000002 l"
    assert parse_split_file(tmp_path / "s.txt") == entries
