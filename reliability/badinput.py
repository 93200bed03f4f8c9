"""Case 3: the bad-input catalogue. Each case damages a copy of the world's data or writes a bad
manifest, runs one real CLI command, and expects exactly one ``error: ...`` line on stderr naming
the culprit (file, key or sample), exit 2 and no traceback. A split line pointing to a missing
frame is the one exception by design: the shard stage skips that triplet and counts it (exit 0);
a split in which *every* line is missing is exit 2.

Each builder gets a fresh folder and returns ``(cli args, needle)``; the needle (a path, key or
phrase) must appear in the error line.
"""

from __future__ import annotations

import json
import random
import shutil
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from reliability.record import Result, derive_seed
from reliability.world import MODELS, STAGES, World, cli, manifest_body, one_line_error, write_manifest

Build = Callable[["Site"], tuple[list[str], str]]
DRIVE = "2000_01_01/2000_01_01_drive_0001_sync"


@dataclass
class Site:
    """A case's private folder, the world and the case's seeded RNG."""

    folder: Path
    world: World
    rng: random.Random

    def kitti(self) -> Path:
        return self.world.kitti_root(self.folder / "kitti")

    def frame(self, root: Path, index: int) -> Path:
        return root / DRIVE / "image_02" / "data" / f"{index:010d}.png"

    def shard_manifest(self, root: Path, split_lines: list[str] | None = None) -> Path:
        split = root / "splits/demo/train_files.txt"
        if split_lines is not None:
            split = self.folder / "split.txt"
            split.write_text("".join(line + "\n" for line in split_lines))
        body = {"seed": 1, "workers": 1, "datasets": {"k": {"format": "kitti_raw", "root": str(root)}},
                "splits": {"train": str(split)},
                "stages": {"shard": {"params": {"dataset": "k", "split": "train", "width": 128, "height": 48,
                                                "samples_per_shard": 2}}}}
        return write_manifest(self.folder / "m.yaml", body)

    def run_shard(self, manifest: Path) -> list[str]:
        return ["run", "shard", "-m", str(manifest), "--cache-root", str(self.folder / "cache")]


def _text_manifest(site: Site, text: str) -> tuple[list[str], str]:
    m = site.folder / "m.yaml"
    m.write_text(text)
    return ["validate", str(m)], str(m)


def _world_manifest(site: Site, edit: Callable[[dict], None]) -> Path:
    body = manifest_body()
    edit(body)
    return write_manifest(site.folder / "m.yaml", body)


def yaml_malformed(site: Site) -> tuple[list[str], str]:
    return _text_manifest(site, "seed: 1\nstages: [synth\n  shard: {}\n")


def key_unknown_top(site: Site) -> tuple[list[str], str]:
    m = _world_manifest(site, lambda b: b.update(seeds=3))
    return ["validate", str(m)], "seeds: unknown key"


def key_unknown_param(site: Site) -> tuple[list[str], str]:
    m = _world_manifest(site, lambda b: b["stages"]["synth"]["params"].update(widht=64))
    return ["validate", str(m)], "stages.synth.params.widht: unknown key"


def key_mistyped(site: Site) -> tuple[list[str], str]:
    m = _world_manifest(site, lambda b: b["stages"]["shard"]["params"].update(width="wide"))
    return ["validate", str(m)], "stages.shard.params.width: expected int"


def stage_unknown(site: Site) -> tuple[list[str], str]:
    m = _world_manifest(site, lambda b: b["stages"].update(sgement={"params": {}}))
    return ["validate", str(m)], "stages.sgement: unknown stage"


def dataset_root_missing(site: Site) -> tuple[list[str], str]:
    missing = site.folder / "no-such-kitti"
    body = {"datasets": {"k": {"format": "kitti_raw", "root": str(missing)}}, "stages": {}}
    m = write_manifest(site.folder / "m.yaml", body)
    return ["validate", str(m)], str(missing)


def split_all_missing(site: Site) -> tuple[list[str], str]:
    root = site.kitti()
    m = site.shard_manifest(root, [f"{DRIVE} {n} l" for n in (40, 41, 42)])
    return site.run_shard(m), "no triplets"


def split_empty(site: Site) -> tuple[list[str], str]:
    root = site.kitti()
    m = site.shard_manifest(root, ["", "   "])
    return site.run_shard(m), f"{site.folder / 'split.txt'}: split file has no entries"


def split_malformed(site: Site) -> tuple[list[str], str]:
    root = site.kitti()
    m = site.shard_manifest(root, [f"{DRIVE} 1 l", f"{DRIVE} 2"])
    return site.run_shard(m), f"{site.folder / 'split.txt'}:2"


def png_zero_byte(site: Site) -> tuple[list[str], str]:
    root = site.kitti()
    victim = site.frame(root, site.rng.randint(1, 4))
    victim.write_bytes(b"")
    return site.run_shard(site.shard_manifest(root)), str(victim)


def png_corrupt(site: Site) -> tuple[list[str], str]:
    root = site.kitti()
    victim = site.frame(root, site.rng.randint(1, 4))
    junk = bytes(site.rng.randrange(256) for _ in range(2000))
    victim.write_bytes(b"\x89PNG\r\n\x1a\n" + junk)  # a PNG signature, then garbage
    return site.run_shard(site.shard_manifest(root)), str(victim)


def triplet_sizes(site: Site) -> tuple[list[str], str]:
    root = site.kitti()
    victim = site.frame(root, 3)
    img = cv2.imread(str(victim), cv2.IMREAD_COLOR)
    cv2.imwrite(str(victim), cv2.resize(img, (96, 40)))
    return site.run_shard(site.shard_manifest(root)), "frames of different sizes"


def calib_missing_key(site: Site) -> tuple[list[str], str]:
    root = site.kitti()
    calib = root / "2000_01_01" / "calib_cam_to_cam.txt"
    calib.write_text("".join(ln + "\n" for ln in calib.read_text().splitlines() if not ln.startswith("P_rect_02")))
    return site.run_shard(site.shard_manifest(root)), f"{calib}: missing calibration key 'P_rect_02'"


def _copy_world_cache(site: Site, upto: str) -> Path:
    cache = site.folder / "cache"
    for stage in STAGES[:STAGES.index(upto) + 1]:
        key = site.world.keys[stage]
        shutil.copytree(site.world.base / stage / key, cache / stage / key,
                        ignore=shutil.ignore_patterns(".locks", ".staging"))
    return cache


def flow_png_8bit(site: Site) -> tuple[list[str], str]:
    flow_root = site.folder / "flow2015"
    shutil.copytree(site.world.base / "synth" / site.world.keys["synth"] / "flow2015", flow_root)
    victim = flow_root / "training" / "flow_occ" / "000000_10.png"
    img = cv2.imread(str(victim), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(victim), (img >> 8).astype(np.uint8))  # same picture, 8 bits per channel
    body = manifest_body()
    body["datasets"]["flow"] = {"format": "kitti_flow2015", "root": str(flow_root)}
    body["stages"]["evaluate-flow"] = {"params": {"dataset": "flow", "samples": 0}}
    m = write_manifest(site.folder / "m.yaml", body)
    cache = _copy_world_cache(site, "train")
    return ["run", "evaluate-flow", "-m", str(m), "--cache-root", str(cache)], str(victim)


def checkpoint_other_arch(site: Site) -> tuple[list[str], str]:
    import torch

    from jdof_pipe.checkpoint import config_to_dict, save_checkpoint
    from jdof_pipe.models import DepthNet, ModelConfig

    cfg = ModelConfig.from_dict(MODELS)
    torch.manual_seed(site.rng.randrange(2**31))
    depth = DepthNet(cfg.depth.widths, cfg.num_scales)  # a DepthNet's weights in a flownet checkpoint
    ckpt = site.folder / "not-a-flownet.pt"
    save_checkpoint(ckpt, "flownet", {"config": config_to_dict(cfg), "state_dict": depth.state_dict(), "info": {}})
    body = manifest_body()
    body["stages"]["flow"]["params"].update(source="checkpoint", checkpoint=str(ckpt))
    m = write_manifest(site.folder / "m.yaml", body)
    cache = _copy_world_cache(site, "shard")
    return ["run", "flow", "-m", str(m), "--cache-root", str(cache)], f"{ckpt}: checkpoint from another architecture"


CATALOGUE: list[tuple[str, str, Build]] = [
    ("yaml-malformed", "`validate` a manifest with an unclosed YAML flow sequence", yaml_malformed),
    ("key-unknown", "`validate` a manifest with an unknown top-level key `seeds`", key_unknown_top),
    ("key-misspelt", "`validate` with the synth param misspelt `widht`", key_unknown_param),
    ("key-mistyped", "`validate` with shard `width: wide` (a string for an int)", key_mistyped),
    ("stage-unknown", "`validate` with a stage `sgement`", stage_unknown),
    ("dataset-root-missing", "`validate` a kitti_raw dataset whose root does not exist", dataset_root_missing),
    ("split-all-missing", "`run shard` with a split whose every line names a missing frame", split_all_missing),
    ("split-empty", "`run shard` with a split file of blank lines", split_empty),
    ("split-malformed", "`run shard` with a split line lacking its side (l/r)", split_malformed),
    ("png-zero-byte", "`run shard` with a frame truncated to 0 bytes (seeded frame)", png_zero_byte),
    ("png-corrupt", "`run shard` with a frame of PNG signature + seeded random bytes", png_corrupt),
    ("triplet-sizes", "`run shard` with frame t+1 of a triplet resized to 96x40", triplet_sizes),
    ("calib-missing-key", "`run shard` with P_rect_02 removed from calib_cam_to_cam.txt", calib_missing_key),
    ("flow-png-8bit", "`run evaluate-flow` with a GT flow PNG rewritten as 8-bit", flow_png_8bit),
    ("checkpoint-arch", "`run flow` (source: checkpoint) on a flownet checkpoint holding DepthNet weights",
     checkpoint_other_arch),
]


def case_site(world: World, work: Path, base_seed: int, case: str) -> tuple[Site, int]:
    """A case's fresh private folder and seeded RNG, and the seed."""
    seed = derive_seed(base_seed, "input", case)
    folder = work / "input" / case
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    return Site(folder, world, random.Random(seed)), seed


def _one(world: World, work: Path, base_seed: int, case: str, action: str, build: Build) -> Result:
    site, seed = case_site(world, work, base_seed, case)
    try:
        args, needle = build(site)
        res = cli(*args)
    except Exception as exc:  # the case's own setup failed
        return Result(f"input-{case}", "input", action, "exit 2, one line naming it", f"setup raised {exc!r}",
                      False, seed)
    ok, text = one_line_error(res)
    named = needle in res.stderr
    return Result(f"input-{case}", "input", action, f"exit 2, one `error:` line containing `{needle}`, no traceback",
                  text + ("" if named else f" (does not contain {needle!r})"), ok and named, seed)


def split_some_missing(world: World, work: Path, base_seed: int) -> Result:
    """A split line naming a missing frame among good ones: skipped, counted, exit 0."""
    site, seed = case_site(world, work, base_seed, "split-some-missing")
    folder = site.folder
    root = site.kitti()
    missing = 40 + site.rng.randrange(50)
    m = site.shard_manifest(root, [f"{DRIVE} 1 l", f"{DRIVE} {missing} l", f"{DRIVE} 2 l"])
    res = cli(*site.run_shard(m))
    summary = {}
    for meta in (folder / "cache" / "shard").glob("*/meta.json"):
        summary = json.loads(meta.read_text()).get("summary", {})
    skipped = summary.get("skipped", [])
    line = next((ln for ln in res.stdout.splitlines() if "skipped 1 split entries" in ln), "")
    ok = (res.returncode == 0 and summary.get("triplets") == 2 and summary.get("skipped_no_neighbour") == 1
          and f"{missing:010d}" in skipped[0]["key"] and "missing frame" in skipped[0]["reason"]
          and f"{missing:010d}" in line)
    obs = (f"exit {res.returncode}; summary: {summary.get('triplets')} triplets, "
           f"{summary.get('skipped_no_neighbour')} skipped ({skipped[0]['reason'][:80] if skipped else '-'}); "
           f"console: {line[:160] or '(nothing)'!r}")
    return Result("input-split-some-missing", "input",
                  f"`run shard` with a split of 2 good lines and one naming missing frame {missing}",
                  "exit 0; the triplet is skipped, counted in the entry's summary and named on the console",
                  obs, ok, seed)


def bad_input_cases(world: World, work: Path, base_seed: int, parallel: int = 2) -> list[Result]:
    """Every catalogue case (two CLI processes at a time), then the skip-and-count case."""
    with ThreadPoolExecutor(max_workers=parallel) as pool:
        rows = list(pool.map(lambda c: _one(world, work, base_seed, *c), CATALOGUE))
    rows.append(split_some_missing(world, work, base_seed))
    return rows
