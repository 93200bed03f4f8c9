"""The shard stage on a KITTI-raw-layout world: tar shards readable by plain webdataset, the triplet
index, and bad frames (exit 2 naming the file, or skipped and listed with on_bad_frame: skip)."""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from jdof_pipe.errors import UserError
from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run

SYNTH = {"width": 128, "height": 48, "drives": 2, "frames_per_drive": 6, "flow2015_pairs": 0,
         "cityscapes_sequences": 0, "test_drives": 1}


def _quiet(_: str) -> None:
    pass


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny synthetic KITTI raw root (copied out of the cache so tests may damage it)."""
    tmp = tmp_path_factory.mktemp("world")
    m = tmp / "m.yaml"
    m.write_text(yaml.safe_dump({"seed": 3, "cache_root": "cache", "stages": {"synth": {"params": SYNTH}}}))
    reg = Registry.from_entry_points()
    man = load_manifest(m, reg)
    run(man, reg, ["synth"], workers=1, echo=_quiet)
    src = resolve(man, reg)["synth"].entry.path
    dst = tmp / "kitti"
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("parts", "meta.json", ".locks", ".staging"))
    return dst


def _shard_manifest(tmp_path: Path, root: Path, **params) -> Path:
    m = tmp_path / "s.yaml"
    m.write_text(yaml.safe_dump({
        "cache_root": "cache", "datasets": {"k": {"format": "kitti_raw", "root": str(root)}},
        "splits": {"train": str(root / "splits/demo/train_files.txt")},
        "stages": {"shard": {"params": {"dataset": "k", "split": "train", "width": 64, "height": 24,
                                        "samples_per_shard": 3, **params}}}}))
    return m


def _run(m: Path):
    reg = Registry.from_entry_points()
    man = load_manifest(m, reg)
    run(man, reg, ["shard"], workers=1, echo=_quiet)
    return resolve(man, reg)["shard"].entry


def test_shards_read_by_plain_webdataset(tmp_path: Path, world: Path) -> None:
    import webdataset as wds

    entry = _run(_shard_manifest(tmp_path, world))
    table = pq.read_table(entry.file("triplets.parquet"))
    shards = json.loads(entry.file("shards.json").read_text())
    n_split = len((world / "splits/demo/train_files.txt").read_text().split("\n")) - 1
    assert table.num_rows == n_split == sum(s["count"] for s in shards)  # frames 1..F-2 all have neighbours
    assert [s["count"] for s in shards] == [3, 1]
    seen = []
    for s in shards:
        for sample in wds.WebDataset(str(entry.file(s["path"])), shardshuffle=False):
            seen.append(sample["__key__"])
            meta = json.loads(sample["meta.json"])
            K = np.load(io.BytesIO(sample["k.npy"]), allow_pickle=False)
            assert K.shape == (3, 3) and meta["drive"] in sample["__key__"]
            assert sample["cur.jpg"][:2] == b"\xff\xd8"  # a JPEG
    assert seen == table.column("key").to_pylist()
    row = table.slice(0, 1).to_pylist()[0]
    assert (row["width"], row["height"]) == (64, 24) and row["prev"].endswith(f"{row['frame'] - 1:010d}.png")


def test_corrupt_frame_exit_2_or_skip(tmp_path: Path, world: Path) -> None:
    bad_world = tmp_path / "bad"
    shutil.copytree(world, bad_world)
    first = (bad_world / "splits/demo/train_files.txt").read_text().split("\n")[0].split()
    victim = bad_world / first[0] / "image_02/data" / f"{int(first[1]):010d}.png"
    victim.write_bytes(victim.read_bytes()[:100])  # truncated PNG
    with pytest.raises(UserError, match=str(victim)):
        _run(_shard_manifest(tmp_path, bad_world))
    entry = _run(_shard_manifest(tmp_path, bad_world, on_bad_frame="skip"))
    summary = entry.meta()["summary"]
    assert summary["bad_frames_skipped"] == 2  # the first centre frame: cur of its triplet, prev of the next
    assert all(str(victim) in b["reason"] for b in summary["bad_frames"])
    assert summary["triplets"] == pq.read_table(entry.file("triplets.parquet")).num_rows


def test_missing_neighbours_are_skipped_and_counted(tmp_path: Path, world: Path) -> None:
    split = tmp_path / "edge_split.txt"
    drive = (world / "splits/demo/train_files.txt").read_text().split()[0]
    split.write_text(f"{drive} 0000000000 l\n{drive} 0000000002 l\n")
    m = _shard_manifest(tmp_path, world)
    spec = yaml.safe_load(m.read_text())
    spec["splits"]["train"] = str(split)
    m.write_text(yaml.safe_dump(spec))
    entry = _run(m)
    summary = entry.meta()["summary"]
    assert summary["triplets"] == 1 and summary["skipped_no_neighbour"] == 1
    assert "missing frame t-1" in summary["skipped"][0]["reason"]
