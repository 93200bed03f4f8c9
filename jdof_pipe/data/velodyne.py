"""KITTI velodyne scans and the sparse ground-truth depth they project to (KITTI raw protocol).

A scan ``velodyne_points/data/%010d.bin`` is little-endian float32 ``(N, 4)``: x forward,
y left, z up (metres) and reflectance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jdof_pipe.data.calib import velo_to_image
from jdof_pipe.errors import UserError


def load_velodyne_points(path: str | Path) -> np.ndarray:
    """Read a velodyne ``.bin`` as float32 ``(N, 4)`` (x, y, z, reflectance)."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: velodyne file not found")
    nbytes = path.stat().st_size
    if nbytes == 0:
        raise UserError(f"{path}: velodyne file is empty (0 bytes; a scan has points)")
    if nbytes % 16:
        raise UserError(f"{path}: size {nbytes} bytes is not a multiple of 16 (float32 x, y, z, r)")
    return np.fromfile(path, dtype="<f4").reshape(-1, 4)


def generate_depth_map(
    calib_dir: str | Path, velo_path: str | Path, cam: int = 2, vel_depth: bool = False
) -> np.ndarray:
    """Sparse depth ``(H, W)`` float32 of camera ``cam`` from one velodyne scan (0 = no point).

    Points with velodyne x < 0 are dropped; the rest go through
    ``P_rect_0c · R_rect_00 · [R|T]_velo_to_cam``. The pixel is ``round(u) - 1, round(v) - 1``
    (``np.round``: halves to even), as in the KITTI devkit's 1-based convention kept by the
    standard Eigen export; points outside ``S_rect_0c`` are dropped. The stored value is the
    point's depth in rectified camera ``cam`` (third homogeneous coordinate), or its velodyne x
    when ``vel_depth`` (what the Eigen GT export stores). Where several points share a pixel the
    smallest value wins; negative values are then zeroed.
    """
    p, (w, h) = velo_to_image(calib_dir, cam)
    velo = load_velodyne_points(velo_path).astype(np.float64)
    velo = velo[velo[:, 0] >= 0]
    pts = np.concatenate([velo[:, :3], np.ones((len(velo), 1))], axis=1) @ p.T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = pts[:, :2] / pts[:, 2:3]
    value = velo[:, 0] if vel_depth else pts[:, 2]
    ok = np.isfinite(uv).all(axis=1)
    col = np.round(uv[ok, 0]) - 1
    row = np.round(uv[ok, 1]) - 1
    value = value[ok]
    inside = (col >= 0) & (row >= 0) & (col < w) & (row < h)
    lin = row[inside].astype(np.int64) * w + col[inside].astype(np.int64)
    value = value[inside]
    if not len(value):
        raise UserError(f"{velo_path}: none of its {len(velo)} forward points projects into camera {cam} "
                        f"(a damaged scan, or the calibration in {calib_dir} does not belong to it)")
    order = np.lexsort((value, lin))  # by pixel, then by value: the first of each pixel wins
    lin, value = lin[order], value[order]
    first = np.ones(len(lin), dtype=bool)
    first[1:] = lin[1:] != lin[:-1]
    depth = np.zeros(h * w, dtype=np.float64)
    depth[lin[first]] = value[first]
    depth[depth < 0] = 0.0
    return depth.reshape(h, w).astype(np.float32)
