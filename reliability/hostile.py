"""Case 3, continued: hostile and careless input (issue #19). Each case runs one real CLI command
and expects exit 2 with one ``error:`` line naming the culprit, no traceback, within bounded time
(and, for the alias bomb, bounded memory: the command runs under a 1 GiB address-space limit).
"""

from __future__ import annotations

import json
import resource
import time
from pathlib import Path

import yaml

from reliability.badinput import DRIVE, Site, _copy_world_cache, _world_manifest, case_site
from reliability.record import Result
from reliability.world import World, cli, one_line_error, write_manifest

ALIAS_BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{n}: &{n} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n"
    for p, n in zip("abcdefgh", "bcdefghi")) + "stages: {}\n"


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))


def alias_bomb(site: Site) -> tuple[list[str], str]:
    m = site.folder / "m.yaml"
    m.write_text(ALIAS_BOMB)  # 9 levels of 9 aliases: 9^9 = 387 million nodes once expanded
    return ["validate", str(m)], "YAML nodes"


def duplicate_key(site: Site) -> tuple[list[str], str]:
    m = site.folder / "m.yaml"
    m.write_text("seed: 1\nstages:\n  synth: {}\nseed: 2\n")
    return ["validate", str(m)], f"{m}:4: seed: duplicate key (first given at line 1)"


def empty_manifest(site: Site) -> tuple[list[str], str]:
    m = site.folder / "m.yaml"
    m.write_text("# nothing here\n")
    return ["validate", str(m)], "manifest is empty"


def negative_workers(site: Site) -> tuple[list[str], str]:
    m = _world_manifest(site, lambda b: None)
    return ["run", "synth", "-m", str(m), "--cache-root", str(site.folder / "cache"), "--workers", "-3"], \
        "--workers must be at least 1"


def out_under_a_file(site: Site) -> tuple[list[str], str]:
    m = _world_manifest(site, lambda b: None)
    cache = _copy_world_cache(site, "segment")
    key = json.loads(next((cache / "shard").glob("*/shards.json")).read_text())[0]["keys"][0]
    blocker = site.folder / "a-file"
    blocker.write_text("x")
    out = blocker / "x.png"
    return ["cache", "show-sample", key, "-m", str(m), "--cache-root", str(cache), "--out", str(out)], str(out)


def split_not_a_split(site: Site) -> tuple[list[str], str]:
    """A split path pointing at some other text file: named, but its content is not echoed back."""
    secret = site.folder / "elsewhere" / "notes.txt"
    secret.parent.mkdir()
    secret.write_text("token=s3cr3t-value\n")
    root = site.kitti()
    body = {"seed": 1, "workers": 1, "datasets": {"k": {"format": "kitti_raw", "root": str(root)}},
            "splits": {"train": str(secret)},
            "stages": {"shard": {"params": {"dataset": "k", "split": "train", "width": 128, "height": 48}}}}
    m = write_manifest(site.folder / "m" / "m.yaml", body)
    return site.run_shard(m), f"{secret}:1"


def velodyne_zero_byte(site: Site) -> tuple[list[str], str]:
    root = site.kitti()
    victim = root / DRIVE / "velodyne_points" / "data" / "0000000002.bin"
    victim.write_bytes(b"")
    split = site.folder / "test.txt"
    split.write_text(f"{DRIVE} 2 l\n")
    body = {"seed": 1, "workers": 1, "datasets": {"k": {"format": "kitti_raw", "root": str(root)}},
            "splits": {"test": str(split)},
            "stages": {"export-gt": {"params": {"dataset": "k", "split": "test", "protocol": "eigen"}}}}
    m = write_manifest(site.folder / "m.yaml", body)
    return ["run", "export-gt", "-m", str(m), "--cache-root", str(site.folder / "cache")], str(victim)


def all_frames_bad(site: Site) -> tuple[list[str], str]:
    root = site.kitti()
    for png in (root / DRIVE / "image_02" / "data").glob("*.png"):
        png.write_bytes(b"")
    m = site.shard_manifest(root, [f"{DRIVE} {n} l" for n in (1, 2, 3)])
    body = yaml.safe_load(m.read_text())
    body["stages"]["shard"]["params"]["on_bad_frame"] = "skip"
    write_manifest(m, body)
    return site.run_shard(m), "was skipped as a bad frame"


CATALOGUE = [
    ("yaml-alias-bomb", "`validate` a 400-byte manifest whose aliases expand to 9^9 nodes (1 GiB memory limit)",
     alias_bomb),
    ("yaml-duplicate-key", "`validate` a manifest giving `seed` twice", duplicate_key),
    ("manifest-empty", "`validate` a manifest holding only a comment", empty_manifest),
    ("workers-negative", "`run synth --workers -3`", negative_workers),
    ("out-under-file", "`cache show-sample --out FILE/x.png` (a path below a regular file)", out_under_a_file),
    ("split-not-a-split", "`run shard` with `splits:` pointing at an unrelated text file outside the manifest's "
     "folder (its content must not be echoed)", split_not_a_split),
    ("velodyne-zero-byte", "`run export-gt` with the frame's velodyne .bin truncated to 0 bytes", velodyne_zero_byte),
    ("all-frames-bad", "`run shard` with `on_bad_frame: skip` and every frame of the drive empty", all_frames_bad),
]


def _one(world: World, work: Path, base_seed: int, case: str, action: str, build) -> Result:
    site, seed = case_site(world, work, base_seed, case)
    try:
        args, needle = build(site)
        t0 = time.perf_counter()
        res = cli(*args, timeout=60, preexec_fn=_limit_memory if case == "yaml-alias-bomb" else None)
        seconds = time.perf_counter() - t0
    except Exception as exc:  # the case's own setup failed, or the command hung
        return Result(f"input-{case}", "input", action, "exit 2, one line naming it", f"raised {exc!r}", False, seed)
    ok, text = one_line_error(res)
    named = needle in res.stderr
    leaked = "s3cr3t" in res.stderr + res.stdout
    obs = (text + ("" if named else f" (does not contain {needle!r})") + (" (echoes the file's content)" if leaked else "")
           + f"; {seconds:.1f} s")
    return Result(f"input-{case}", "input", action, f"exit 2, one `error:` line containing `{needle}`, no traceback",
                  obs, ok and named and not leaked, seed)


def hostile_cases(world: World, work: Path, base_seed: int) -> list[Result]:
    return [_one(world, work, base_seed, *c) for c in CATALOGUE]
