"""Stage ``synth``: the synthetic KITTI-format world with exact ground truth (DESIGN §7).

Inputs:      none: everything comes from the params below and the manifest seed.
Params:      ``PARAMS`` (the defaults live here, once).
Outputs:     the entry directory IS the dataset root::

                 <date>/calib_cam_to_cam.txt, calib_velo_to_cam.txt, calib_imu_to_velo.txt
                 <date>/<date>_drive_NNNN_sync/   frames, velodyne, exact GT (jdof_pipe.data.synth.writer)
                 splits/<split>/train_files.txt, val_files.txt, test_files.txt   (monodepth2 format)
                 flow2015/training/               KITTI Flow 2015 layout (jdof_pipe.data.synth.flow2015)
                 cityscapes/                      Cityscapes sequence layout (jdof_pipe.data.synth.cityscapes)
                 synth.json                       params, K, drives, where the GT is

             Split files list each drive's frames 1..F-2 (those with both neighbours), side ``l``
             (and ``r`` in train when stereo); the last ``test_drives`` drives form val and test
             (the same list), the others train; an empty list falls back to every drive.
Parts:       ``drive_NNNN`` (one per drive), ``flow2015``, ``cityscapes`` (when their counts are > 0);
             ``finalize`` writes the calib files, the splits and ``synth.json``.
Resources:   1 cpu per part, well under 1 GB; ~0.1 s per 416x128 frame with its GT.
Determinism: each part's RNG is ``SeedSequence([manifest seed, seed_offset, part kind, index])``, so
             parts are independent and the same seed gives byte-identical files.
"""

from __future__ import annotations

import json
import re
from typing import Any, Mapping

import numpy as np

from jdof_pipe.data.synth import cityscapes as cs
from jdof_pipe.data.synth import flow2015, velodyne
from jdof_pipe.data.synth.camera import intrinsics
from jdof_pipe.data.synth.drive import sample_scene
from jdof_pipe.data.synth.scene import SceneConfig
from jdof_pipe.data.synth.writer import WriteOptions, drive_folder, write_calib, write_drive
from jdof_pipe.errors import UserError
from jdof_pipe.stage import Context, Param, PartWriter, Resources, Stage

PARAMS = {
    "width": Param(416, int, "image width (px)", minimum=16),
    "height": Param(128, int, "image height (px)", minimum=16),
    "intrinsics": Param([0.5810, 1.9241, 0.4912, 0.4623], list,
                        "normalised fx/W, fy/H, cx', cy' (KITTI's; cx = cx' W - 0.5)", item=float),
    "drives": Param(2, int, "number of drives", minimum=1),
    "frames_per_drive": Param(20, int, "frames per drive", minimum=3),
    "fps": Param(10.0, float, "frame rate (Hz)", minimum=1.0),
    "date": Param("2000_01_01", str, "the date folder name (YYYY_MM_DD)"),
    "parked_cars": Param(6, int, "static cars per scene", minimum=0),
    "oncoming_cars": Param(2, int, "oncoming cars per scene", minimum=0),
    "lead_cars": Param(1, int, "cars ahead in the ego lane per scene", minimum=0),
    "crossing_cars": Param(1, int, "cars crossing at the intersection ahead per scene", minimum=0),
    "ego_speed": Param([6.0, 12.0], list, "ego mean speed range [min, max] (m/s)", item=float),
    "car_speed": Param([4.0, 11.0], list, "moving cars' speed range [min, max] (m/s)", item=float),
    "crossing_ahead": Param([15.0, 35.0], list, "distance of the crossing cars' intersection beyond the ego "
                            "car's last position, range [min, max] (m; under about 12 m the next "
                            "intersection is used)", item=float),
    "max_curvature": Param(0.01, float, "largest road curvature (1/m); a third of the drives are straight",
                           minimum=0.0),
    "camera_height": Param(1.65, float, "camera height above the road (m)", minimum=0.3),
    "noise": Param(0.0, float, "sensor noise std in 8-bit levels (0 = none)", minimum=0.0),
    "stereo": Param(False, bool, "also render image_03 (the right camera)"),
    "velodyne_beams": Param(64, int, "scan lines of the velodyne-like scans", minimum=1),
    "velodyne_range": Param(120.0, float, "velodyne max range (m)", minimum=1.0),
    "calib_one_based": Param(False, bool, "write P_rect in the devkit's 1-based pixel convention (see "
                             "jdof_pipe.data.synth.velodyne)"),
    "flow_sky": Param(False, bool, "mark sky pixels valid in the flow GT (KITTI has none there)"),
    "split": Param("demo", str, "split folder name under splits/"),
    "test_drives": Param(1, int, "drives (the last ones) that form the val/test split", minimum=0),
    "flow2015_pairs": Param(10, int, "pairs in the Flow 2015-layout set (0 = none)", minimum=0),
    "cityscapes_sequences": Param(2, int, "Cityscapes-layout sequences (0 = none)", minimum=0),
    "cityscapes_frames": Param(3, int, "frames per Cityscapes-layout sequence", minimum=3),
    "cityscapes_width": Param(512, int, "Cityscapes-layout image width (px)", minimum=16),
    "cityscapes_height": Param(256, int, "Cityscapes-layout image height (px)", minimum=16),
    "cityscapes_city": Param("synthville", str, "city name of the Cityscapes-layout set"),
    "seed_offset": Param(0, int, "added to the manifest seed's stream (a different world, same manifest)"),
}
MAX_CURVATURE = 0.05
PART_KIND = {"drive": 1, "flow2015": 2, "cityscapes": 3}
_NAME = re.compile(r"[A-Za-z0-9_.-]+")


def _range(p: Mapping[str, Any], key: str) -> tuple[float, float]:
    lo, hi = (float(v) for v in p[key])
    return lo, hi


def _validate(params: Mapping[str, Any], manifest: Any) -> None:
    def where(key: str) -> str:
        loc = manifest.where("stages", "synth", "params", key) if manifest is not None else "manifest"
        return f"{loc}: stages.synth.params.{key}"

    for key in ("ego_speed", "car_speed"):
        v = params[key]
        if len(v) != 2 or not 0.0 <= float(v[0]) <= float(v[1]):
            raise UserError(f"{where(key)}: expected [min, max] with 0 <= min <= max, got {v!r}")
    v = params["crossing_ahead"]
    if len(v) != 2 or not 0.0 <= float(v[0]) <= float(v[1]):
        raise UserError(f"{where('crossing_ahead')}: expected [min, max] with 0 <= min <= max, got {v!r}")
    if float(params["ego_speed"][0]) <= 0.0:
        raise UserError(f"{where('ego_speed')}: the ego car must move (min > 0), got {params['ego_speed']!r}")
    k = params["intrinsics"]
    if len(k) != 4 or min(float(x) for x in k[:2]) <= 0:
        raise UserError(f"{where('intrinsics')}: expected 4 numbers fx/W, fy/H, cx', cy' with fx, fy > 0, got {k!r}")
    if not re.fullmatch(r"[0-9]{4}_[0-9]{2}_[0-9]{2}", params["date"]):
        raise UserError(f"{where('date')}: expected YYYY_MM_DD, got {params['date']!r}")
    for key in ("split", "cityscapes_city"):
        if not _NAME.fullmatch(params[key]) or params[key] in (".", ".."):
            raise UserError(f"{where(key)}: expected a plain name of [A-Za-z0-9_.-], got {params[key]!r}")
    if float(params["max_curvature"]) > MAX_CURVATURE:
        raise UserError(f"{where('max_curvature')}: at most {MAX_CURVATURE} (turn radius >= 20 m), "
                        f"got {params['max_curvature']}")
    if params["test_drives"] > params["drives"]:
        raise UserError(f"{where('test_drives')}: {params['test_drives']} > drives ({params['drives']})")


def scene_config(p: Mapping[str, Any], cityscapes: bool = False) -> SceneConfig:
    """The scene sampler's config for these params (the Cityscapes-layout set's when ``cityscapes``)."""
    return SceneConfig(
        width=p["cityscapes_width"] if cityscapes else p["width"],
        height=p["cityscapes_height"] if cityscapes else p["height"],
        intrinsics=cs.normalised_intrinsics() if cityscapes else tuple(float(v) for v in p["intrinsics"]),
        fps=cs.FPS if cityscapes else float(p["fps"]), ego_speed=_range(p, "ego_speed"),
        car_speed=_range(p, "car_speed"), crossing_ahead=_range(p, "crossing_ahead"), parked=p["parked_cars"],
        oncoming=p["oncoming_cars"],
        lead=p["lead_cars"], crossing=p["crossing_cars"], max_curvature=float(p["max_curvature"]),
        camera_height=cs.CAMERA_HEIGHT if cityscapes else float(p["camera_height"]),
    )


def _options(p: Mapping[str, Any]) -> WriteOptions:
    return WriteOptions(noise=float(p["noise"]), stereo=bool(p["stereo"]), beams=p["velodyne_beams"],
                        max_range=float(p["velodyne_range"]), one_based=bool(p["calib_one_based"]),
                        flow_sky=bool(p["flow_sky"]))


def part_rng(seed: int, offset: int, kind: str, index: int) -> np.random.Generator:
    """The RNG of one part: independent of every other part, fixed by (seed, offset, kind, index)."""
    mask = 2**63 - 1
    return np.random.default_rng(np.random.SeedSequence([seed & mask, offset & mask, PART_KIND[kind], index]))


def _parts(ctx: Context) -> list[str]:
    p = ctx.params
    parts = [f"drive_{n:04d}" for n in range(1, p["drives"] + 1)]
    parts += ["flow2015"] * (p["flow2015_pairs"] > 0) + ["cityscapes"] * (p["cityscapes_sequences"] > 0)
    return parts


def _run_part(ctx: Context, part: str, writer: PartWriter) -> None:
    p, opts = ctx.params, _options(ctx.params)
    if part.startswith("drive_"):
        n = int(part.split("_")[1])
        rng = part_rng(ctx.seed, p["seed_offset"], "drive", n)
        scene = sample_scene(rng, scene_config(p), p["frames_per_drive"])
        write_drive(writer.path, scene, p["date"], drive_folder(p["date"], n), opts, rng)
    elif part == "flow2015":
        rng = part_rng(ctx.seed, p["seed_offset"], "flow2015", 0)
        for i in range(p["flow2015_pairs"]):
            flow2015.write_pair(writer.path, sample_scene(rng, scene_config(p), 2), i, opts, rng)
    elif part == "cityscapes":
        rng = part_rng(ctx.seed, p["seed_offset"], "cityscapes", 0)
        for s in range(p["cityscapes_sequences"]):
            scene = sample_scene(rng, scene_config(p, cityscapes=True), p["cityscapes_frames"], hood=True)
            cs.write_sequence(writer.path, scene, s, p["cityscapes_city"], "train", opts.noise, rng)
    else:
        raise ValueError(f"unknown synth part {part!r}")


def split_lists(p: Mapping[str, Any]) -> dict[str, list[str]]:
    """``{file name: lines}`` of the split files (see the module docstring)."""
    n, test_n = p["drives"], p["test_drives"]
    folders = [f"{p['date']}/{drive_folder(p['date'], d)}" for d in range(1, n + 1)]
    train_f, test_f = folders[: n - test_n] or folders, folders[n - test_n:] or folders
    frames = range(1, p["frames_per_drive"] - 1)
    sides = ("l", "r") if p["stereo"] else ("l",)
    train = [f"{f} {i} {s}" for f in train_f for i in frames for s in sides]
    test = [f"{f} {i} l" for f in test_f for i in frames]
    return {"train_files.txt": train, "val_files.txt": test, "test_files.txt": test}


def _finalize(ctx: Context, writer: PartWriter) -> None:
    p = ctx.params
    K = intrinsics(p["width"], p["height"], tuple(float(v) for v in p["intrinsics"]))
    write_calib(writer.path, p["date"], velodyne.calib_texts(K, p["width"], p["height"], bool(p["calib_one_based"])))
    for name, lines in split_lists(p).items():
        writer.path(f"splits/{p['split']}/{name}").write_text("".join(x + "\n" for x in lines), encoding="utf-8")
    summary = {
        "params": dict(p), "seed": ctx.seed, "K": K.tolist(), "image_size": [p["width"], p["height"]],
        "drives": [f"{p['date']}/{drive_folder(p['date'], d)}" for d in range(1, p["drives"] + 1)],
        "gt": {"depth": "<drive>/proj_depth/groundtruth/image_02/%010d.png", "flow": "<drive>/gt/flow/%010d.png",
               "objects": "<drive>/gt/obj/%010d.png + gt/objects.json",
               "poses": "<drive>/gt/poses.txt (T_t: cam t -> t+1)",
               "flow2015": "flow2015/training" if p["flow2015_pairs"] else None,
               "cityscapes": "cityscapes" if p["cityscapes_sequences"] else None},
    }
    writer.path("synth.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")


STAGE = Stage(
    name="synth",
    version="1",
    doc="synthetic KITTI-format driving world with exact depth, flow, poses, object masks and velodyne",
    params=PARAMS,
    outputs=["<date>/calib_*.txt", "<date>/<drive>/**", "splits/<split>/*_files.txt", "flow2015/training/**",
             "cityscapes/**", "synth.json"],
    parts=_parts,
    run_part=_run_part,
    finalize=_finalize,
    validate=_validate,
    resources=Resources(cpus=1, mem="2G", time="00:30:00"),
    seeded=True,
)
