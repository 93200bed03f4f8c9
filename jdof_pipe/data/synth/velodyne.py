"""Velodyne-like scans sampled from the exact depth, and KITTI calibration text that maps them back.

Rig (KITTI-like constants): rectified camera c sits at ``X_c = X_rect0 + CAM_OFFSET[c]``; the
rendered camera is camera 2. ``P_rect_0c = K [I | CAM_OFFSET[c]]``, ``R_rect_00`` is a small
rotation and the velodyne -> camera 0 ``[R|T]`` is the usual axis swap (velodyne x forward, y left,
z up) times a small rotation. A scan keeps the pixels of ``beams`` scan lines (elevations +2 to
-24.8 degrees, as an HDL-64E) at a 0.17 degree azimuth step, within ``max_range``; each point
is the pixel's surface point, converted to the velodyne frame by inverting the product
``P_rect_02 R_rect_00 [R|T]`` *as parsed from the written text*, so the KITTI projection of a
point gives back its pixel centre and its depth up to float32 round-off.

``one_based`` writes P in the devkit's 1-based pixel convention (principal point + 1): the
devkit's (and ``generate_depth_map``'s) ``round(u) - 1`` then lands each point on its own pixel,
but K read from the calib file is then one pixel off the rendering K.
"""

from __future__ import annotations

import numpy as np

from jdof_pipe.data.synth.camera import rot_x, rot_z
from jdof_pipe.data.synth.road import yaw_matrix

CAM_OFFSET = {0: (0.0, 0.0, 0.0), 1: (-0.537150, 0.0, 0.0), 2: (0.059850, -0.000358, 0.002746),
              3: (-0.472910, 0.002395, 0.002730)}
R_RECT = {0: (0.0043, -0.0074, 0.0098), 1: (-0.0044, 0.0234, -0.0089), 2: (0.0009, -0.0028, -0.0151),
          3: (0.0024, 0.0168, 0.0072)}  # (rx, ry, rz) rad of R_rect_0c
VELO_AXES = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
VELO_ROT = (0.0148, 0.0075, -0.0006)
VELO_T = (-4.069766e-03, -7.631618e-02, -2.717806e-01)
IMU_T = (-8.086759e-01, 3.195559e-01, -7.997231e-01)
CALIB_TIME = "01-Jan-2000 00:00:00"
ELEVATION_DEG = (2.0, -24.8)
AZIMUTH_STEP_DEG = 0.17


def _rot(angles: tuple[float, float, float]) -> np.ndarray:
    rx, ry, rz = angles
    return rot_z(rz) @ yaw_matrix(ry) @ rot_x(rx)


def _fmt(values: np.ndarray | tuple | list) -> str:
    return " ".join(f"{float(v):.6e}" for v in np.ravel(values))


def calib_texts(K: np.ndarray, width: int, height: int, one_based: bool = False) -> dict[str, str]:
    """``{file name: text}`` of ``calib_cam_to_cam.txt``, ``calib_velo_to_cam.txt`` and
    ``calib_imu_to_velo.txt`` for images ``width x height`` rendered with ``K (3, 3)``."""
    kp = K.copy()
    if one_based:
        kp[0, 2] += 1.0
        kp[1, 2] += 1.0
    r_rect0 = _rot(R_RECT[0])
    lines = [f"calib_time: {CALIB_TIME}", "corner_dist: 9.950000e-02"]
    for c in range(4):
        r_rect, t = _rot(R_RECT[c]), np.array(CAM_OFFSET[c])
        p = kp @ np.hstack([np.eye(3), t[:, None]])
        lines += [f"S_0{c}: {_fmt([width, height])}", f"K_0{c}: {_fmt(K)}", f"D_0{c}: {_fmt(np.zeros(5))}",
                  f"R_0{c}: {_fmt(r_rect.T @ r_rect0)}", f"T_0{c}: {_fmt(r_rect.T @ t)}",
                  f"S_rect_0{c}: {_fmt([width, height])}", f"R_rect_0{c}: {_fmt(r_rect)}", f"P_rect_0{c}: {_fmt(p)}"]
    velo = _rot(VELO_ROT) @ VELO_AXES
    return {
        "calib_cam_to_cam.txt": "\n".join(lines) + "\n",
        "calib_velo_to_cam.txt": "\n".join([f"calib_time: {CALIB_TIME}", f"R: {_fmt(velo)}", f"T: {_fmt(VELO_T)}",
                                            "delta_f: 0.000000e+00 0.000000e+00",
                                            "delta_c: 0.000000e+00 0.000000e+00"]) + "\n",
        "calib_imu_to_velo.txt": "\n".join([f"calib_time: {CALIB_TIME}", f"R: {_fmt(_rot((0.0, 0.0, 0.0)))}",
                                            f"T: {_fmt(IMU_T)}"]) + "\n",
    }


def parse_calib_text(text: str) -> dict[str, np.ndarray]:
    """Numeric ``key: values`` lines of a KITTI calib text (text values such as calib_time skipped)."""
    out: dict[str, np.ndarray] = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        try:
            out[key.strip()] = np.array([float(x) for x in value.split()])
        except ValueError:
            continue
    return out


def velo_to_pixel(texts: dict[str, str], cam: int = 2) -> np.ndarray:
    """``P_rect_0c R_rect_00 [R|T]`` ``(3, 4)`` from the calib texts (the KITTI projection)."""
    c2c, v2c = parse_calib_text(texts["calib_cam_to_cam.txt"]), parse_calib_text(texts["calib_velo_to_cam.txt"])
    r_rect = np.eye(4)
    r_rect[:3, :3] = c2c["R_rect_00"].reshape(3, 3)
    rt = np.eye(4)
    rt[:3, :3], rt[:3, 3] = v2c["R"].reshape(3, 3), v2c["T"]
    return c2c[f"P_rect_0{cam}"].reshape(3, 4) @ r_rect @ rt


def scan_pixels(K: np.ndarray, width: int, height: int, beams: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns ``(M,)`` of the scan lines' pixels (each pixel once), row-major order."""
    elev = np.deg2rad(np.linspace(ELEVATION_DEG[0], ELEVATION_DEG[1], beams))
    rows = np.unique(np.round(K[1, 2] - np.tan(elev) * K[1, 1]).astype(np.int64))
    rows = rows[(rows >= 0) & (rows < height)]
    half = np.arctan(max(K[0, 2] + 0.5, width - 0.5 - K[0, 2]) / K[0, 0])
    az = np.deg2rad(np.arange(-np.rad2deg(half), np.rad2deg(half), AZIMUTH_STEP_DEG))
    cols = np.unique(np.round(K[0, 2] + np.tan(az) * K[0, 0]).astype(np.int64))
    cols = cols[(cols >= 0) & (cols < width)]
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    return rr.ravel(), cc.ravel()


def scan(depth: np.ndarray, rgb: np.ndarray, K: np.ndarray, velo_to_pix: np.ndarray, beams: int,
         max_range: float, one_based: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velodyne points ``(N, 4)`` float32 (x, y, z, reflectance) of one frame, and their source
    pixels' rows and columns ``(N,)``. ``depth (H, W)`` camera-2 z (inf = sky), ``rgb (H, W, 3)``."""
    h, w = depth.shape
    rows, cols = scan_pixels(K, w, h, beams)
    z = depth[rows, cols]
    ray = np.stack([(cols - K[0, 2]) / K[0, 0], (rows - K[1, 2]) / K[1, 1], np.ones(len(z))], axis=1)
    with np.errstate(invalid="ignore"):
        dist = z * np.linalg.norm(ray, axis=1)
    keep = np.isfinite(z) & (dist <= max_range)
    rows, cols, z = rows[keep], cols[keep], z[keep]
    o = 1.0 if one_based else 0.0
    target = np.stack([(cols + o) * z, (rows + o) * z, z], axis=1)
    xyz = np.linalg.solve(velo_to_pix[:, :3], (target - velo_to_pix[:, 3]).T).T
    refl = rgb[rows, cols].astype(np.float64) @ np.array([0.299, 0.587, 0.114]) / 255.0
    points = np.concatenate([xyz, refl[:, None]], axis=1).astype("<f4")
    return points, rows, cols
