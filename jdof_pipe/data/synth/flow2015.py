"""A KITTI Flow 2015-layout evaluation set from independent two-frame synthetic scenes.

Under ``<prefix>/training/`` (``%06d`` = pair index)::

    image_2/%06d_10.png, %06d_11.png   frames t, t+1
    flow_occ/%06d_10.png               exact flow of every pixel that lands inside frame t+1,
                                       occluded ones included (KITTI "occ")
    flow_noc/%06d_10.png               the same flow, valid only where visible in both frames ("noc")
    obj_map/%06d_10.png                uint8: 0 = background (static world, parked cars, sky),
                                       1..k = the moving cars, numbered in car order
    calib_cam_to_cam/%06d.txt          the rig's calibration (as in the raw drives)

Sky is left out of both flow masks unless ``flow_sky`` (KITTI has no GT there either).
"""

from __future__ import annotations

import numpy as np

from jdof_pipe.data.kitti_png import encode_flow_png
from jdof_pipe.data.synth import velodyne
from jdof_pipe.data.synth.flow import gt_flow
from jdof_pipe.data.synth.render import render
from jdof_pipe.data.synth.scene import Scene
from jdof_pipe.data.synth.writer import Sink, WriteOptions, flow_valid, write_png


def moving_object_map(scene: Scene, obj: np.ndarray) -> np.ndarray:
    """``obj (H, W)`` car ids -> uint8 map of moving cars only, renumbered 1..k."""
    lut = np.zeros(len(scene.cars) + 1, dtype=np.uint8)
    moving = np.flatnonzero(scene.cars.moving)
    if len(moving) > 255:
        raise ValueError("obj_map is uint8: at most 255 moving cars")
    lut[moving + 1] = np.arange(1, len(moving) + 1, dtype=np.uint8)
    return lut[obj]


def write_pair(sink: Sink, scene: Scene, index: int, opts: WriteOptions, rng: np.random.Generator,
               prefix: str = "flow2015/training") -> None:
    """Frames 0 and 1 of a (two-frame) ``scene`` as sample ``index``."""
    name = f"{index:06d}"
    f0 = render(scene, 0, noise=opts.noise, rng=rng)
    f1 = render(scene, 1, noise=opts.noise, rng=rng)
    write_png(sink(f"{prefix}/image_2/{name}_10.png"), f0.rgb)
    write_png(sink(f"{prefix}/image_2/{name}_11.png"), f1.rgb)
    gt = gt_flow(scene, 0, f0)
    for folder, occluded in (("flow_occ", True), ("flow_noc", False)):
        encoded = encode_flow_png(gt.flow, flow_valid(gt, occluded, opts.flow_sky))
        write_png(sink(f"{prefix}/{folder}/{name}_10.png"), encoded, bgr=True)
    write_png(sink(f"{prefix}/obj_map/{name}_10.png"), moving_object_map(scene, f0.obj))
    text = velodyne.calib_texts(scene.K, scene.width, scene.height, opts.one_based)["calib_cam_to_cam.txt"]
    sink(f"{prefix}/calib_cam_to_cam/{name}.txt").write_text(text, encoding="utf-8")
