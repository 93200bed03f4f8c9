"""Write one synthetic drive in the KITTI raw layout, with its exact ground truth.

Per drive ``<date>/<date>_drive_NNNN_sync/`` (frames ``%010d``)::

    image_02/data/%010d.png             RGB frames (image_03/ too when stereo), timestamps.txt
    velodyne_points/data/%010d.bin      float32 (N, 4) x fwd, y left, z up, reflectance; timestamps.txt
    proj_depth/groundtruth/image_02/%010d.png  exact dense depth (KITTI depth PNG; 0 = sky or > 255 m)
    gt/flow/%010d.png                   flow t -> t+1 (KITTI flow PNG; valid = visible in both frames)
    gt/obj/%010d.png                    uint16 object ids (0 = static world / sky, n = car n)
    gt/objects.json                     per car id: kind, moving, box sizes, colour
    gt/object_poses.npy                 (F, N, 4, 4) float64 car -> world per frame
    gt/cam_to_world.txt                 F lines, 12 numbers: camera -> world, 3x4 row-major (KITTI odometry)
    gt/poses.txt                        F-1 lines, 12 numbers: T_t (camera t -> camera t+1), 3x4 row-major

The calib files (``<date>/calib_*.txt``) are shared by the drives of a date: :func:`write_calib`.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from jdof_pipe.data.kitti_png import encode_depth_png, encode_flow_png
from jdof_pipe.data.synth import velodyne
from jdof_pipe.data.synth.camera import offset_camera, relative_poses
from jdof_pipe.data.synth.flow import FlowGT, gt_flow
from jdof_pipe.data.synth.render import render
from jdof_pipe.data.synth.scene import Scene

Sink = Callable[[str], Path]
MAX_PNG_DEPTH = 255.0


@dataclass(frozen=True)
class WriteOptions:
    """How frames and GT are written (the stage's params)."""

    noise: float
    stereo: bool
    beams: int
    max_range: float
    one_based: bool
    flow_sky: bool


def drive_folder(date: str, number: int) -> str:
    """``<date>_drive_NNNN_sync``."""
    return f"{date}_drive_{number:04d}_sync"


def write_png(path: Path, img: np.ndarray, bgr: bool = False) -> None:
    """RGB ``(H, W, 3)`` (or already-BGR when ``bgr``, e.g. an encoded KITTI flow PNG) or
    single-channel ``(H, W)``, uint8 or uint16. The PNG encoder is deterministic (same bytes)."""
    out = img[:, :, ::-1] if img.ndim == 3 and not bgr else img
    if not cv2.imwrite(str(path), np.ascontiguousarray(out)):
        raise OSError(f"cv2 could not write {path}")


def png_depth(depth: np.ndarray) -> np.ndarray:
    """Depth for a KITTI depth PNG: sky and anything beyond ``MAX_PNG_DEPTH`` become 0 (no GT)."""
    return np.where(np.isfinite(depth) & (depth <= MAX_PNG_DEPTH), depth, 0.0)


def flow_valid(gt: FlowGT, occluded: bool, flow_sky: bool) -> np.ndarray:
    """KITTI-style valid mask: ``visible`` (noc) or ``in_view`` (occ), sky dropped unless ``flow_sky``."""
    valid = gt.in_view if occluded else gt.visible
    return valid if flow_sky else valid & ~gt.sky


def _rows(mats: np.ndarray) -> str:
    return "".join(" ".join(f"{v:.12e}" for v in m[:3].ravel()) + "\n" for m in mats)


def _timestamps(date: str, times: np.ndarray) -> str:
    day = date.replace("_", "-")
    lines = []
    for t in times:
        ns = int(round(float(t) * 1e9)) + 12 * 3600 * 10**9
        sec, frac = divmod(ns, 10**9)
        lines.append(f"{day} {sec // 3600:02d}:{sec // 60 % 60:02d}:{sec % 60:02d}.{frac:09d}\n")
    return "".join(lines)


def write_calib(sink: Sink, date: str, texts: dict[str, str]) -> None:
    """``<date>/calib_cam_to_cam.txt``, ``calib_velo_to_cam.txt``, ``calib_imu_to_velo.txt``."""
    for name, text in texts.items():
        sink(f"{date}/{name}").write_text(text, encoding="utf-8")


def objects_json(scene: Scene) -> list[dict]:
    """Per car: id (its value in the object maps), kind, moving, body/cabin boxes, colour."""
    cars = scene.cars
    return [{"id": n + 1, "kind": cars.kinds[n], "moving": bool(cars.moving[n]),
             "body_box": np.round(cars.boxes[n, 0], 6).tolist(), "cabin_box": np.round(cars.boxes[n, 1], 6).tolist(),
             "color": np.round(cars.colors[n].astype(np.float64), 4).tolist()} for n in range(len(cars))]


def write_drive(sink: Sink, scene: Scene, date: str, drive: str, opts: WriteOptions,
                rng: np.random.Generator) -> int:
    """Render and write every frame and its GT; returns the number of velodyne points written."""
    base = f"{date}/{drive}"
    texts = velodyne.calib_texts(scene.K, scene.width, scene.height, opts.one_based)
    velo_to_pix = velodyne.velo_to_pixel(texts, 2)
    offset = np.array(velodyne.CAM_OFFSET[3]) - np.array(velodyne.CAM_OFFSET[2])
    n_points = 0
    for i in range(scene.frames):
        name = f"{i:010d}"
        frame = render(scene, i, noise=opts.noise, rng=rng)
        write_png(sink(f"{base}/image_02/data/{name}.png"), frame.rgb)
        if opts.stereo:
            right = render(scene, i, offset_camera(scene.cam_to_world[i], offset), opts.noise, rng)
            write_png(sink(f"{base}/image_03/data/{name}.png"), right.rgb)
        depth_png = encode_depth_png(png_depth(frame.depth))
        write_png(sink(f"{base}/proj_depth/groundtruth/image_02/{name}.png"), depth_png)
        write_png(sink(f"{base}/gt/obj/{name}.png"), frame.obj)
        points, _, _ = velodyne.scan(frame.depth, frame.rgb, scene.K, velo_to_pix, opts.beams, opts.max_range,
                                     opts.one_based)
        sink(f"{base}/velodyne_points/data/{name}.bin").write_bytes(points.tobytes())
        n_points += len(points)
        if i + 1 < scene.frames:
            gt = gt_flow(scene, i, frame)
            flow_png = encode_flow_png(gt.flow, flow_valid(gt, False, opts.flow_sky))
            write_png(sink(f"{base}/gt/flow/{name}.png"), flow_png, bgr=True)
    stamps = _timestamps(date, scene.times)
    for folder in ("image_02", "velodyne_points") + (("image_03",) if opts.stereo else ()):
        sink(f"{base}/{folder}/timestamps.txt").write_text(stamps, encoding="utf-8")
    sink(f"{base}/gt/cam_to_world.txt").write_text(_rows(scene.cam_to_world), encoding="utf-8")
    sink(f"{base}/gt/poses.txt").write_text(_rows(relative_poses(scene.cam_to_world)), encoding="utf-8")
    sink(f"{base}/gt/objects.json").write_text(json.dumps(objects_json(scene), indent=1) + "\n", encoding="utf-8")
    buf = io.BytesIO()
    np.save(buf, scene.cars.poses, allow_pickle=False)
    sink(f"{base}/gt/object_poses.npy").write_bytes(buf.getvalue())
    return n_points
