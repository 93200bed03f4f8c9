"""``segment_motion(mode="contact")``: the paper's regions, kept where the flow puts a point off the ground.

Flow alone cannot tell an oncoming car from a static object nearer the camera: both move along
the epipolar lines (:mod:`.residual`). What tells them apart is where that nearer static object
would have to be. With the fitted ego-motion (:mod:`.egomotion`) every pixel's flow gives the depth
``Z`` a *static* point with that flow would have (units of the camera's translation,
:func:`.residual.static_positions`). On the ground plane the inverse depth is linear in the
pixel's ray ``r = K^-1 x``: ``1 / Z = n . r / h`` (``n`` the ground's normal, ``h`` the camera's
height), so a plane fitted to the inverse depths of the image's lower rows (:func:`fit_ground`,
RANSAC over 3-pixel samples) gives, per pixel, the inverse depth ``g`` of the ground seen there.
A static point seen at that pixel stands ``H = h (1 - g Z)`` above the ground; this module calls
``q = 1 - g Z = H / h`` its *apparent height* (camera heights).

* A static point has ``q >= 0`` (``q = 0`` on the road), and ``q`` is its real height.
* A car approaching at ``k - 1`` times our speed shows its real parallax times ``k``: it looks
  ``k`` times nearer, so its wheels float at ``q = 1 - 1 / k`` (0.33 for an oncoming car at half
  our speed, 0.5 at our speed) and its roof below ``q = 1``.
* A car ahead that keeps our speed has no parallax: it looks infinitely far, ``q -> -inf`` (a
  point under the road), and so does one that pulls away (its flow points towards the focus of
  expansion, ``beta = 0``).

Inside each region the paper's edge method finds (:mod:`.regions`), a pixel is kept as moving when
``lo <= q <= hi`` (a car's body floating above its wheels' ground) or ``q < below`` (far beyond
the ground under it); a 5x5 majority vote removes speckle, and what is left of a region becomes a
dynamic region when it keeps the minimum area. A region that *stands* on the ground keeps only its
``q < below`` part: a static object rises from the road, so its pixels hold every height from 0 up
(one reaching the horizon has about ``0.25 / 0.7`` as many pixels at ``0.05 <= q < lo`` as at
``lo <= q <= hi``; a shorter one more), while a floating car has none below its wheels; a region
stands when it has ``stand`` (0.25) times as many such low pixels as floating ones. ``below`` is
far from 0 (-3: four times farther than the ground) because a flow that under-reads a large
displacement (the near field, a border) also reads as "beyond the ground".

With the flow t -> t-1 as well (the ``flow`` stage's ``backward: true``), a pixel is kept as sinking
only where that flow, read the same way under its own fitted ego-motion, sinks too. Where a static
point leaves the view of t+1 (the near field at the image's side on a forward drive), DIS has
nothing to match and its flow may point towards the focus of expansion: a sink, as a car ahead at
our speed is. Frame t-1 still sees that point, and its flow there is a static one; a car that keeps
or beats our speed shows no or negative parallax in both directions. Floating pixels are tested
forward only.

What this cannot see: a car approaching slower than about a third of our speed (its wheels float
below ``lo``), a car whose region also holds enough road or kerb at low heights (it reads as
standing), and static pixels at car height whose region holds none of their lower part (the middle
of a facade or a hedge cut off by the region's outline). Above the horizon (``g <= 0``: no ground
there) nothing is kept. Without translation (a still or purely turning camera) or without a
ground fit there are no depths, and the paper's regions are returned as they are.
"""

from __future__ import annotations

import cv2
import numpy as np

from jdof_pipe.segmentation.egomotion import EgoMotion
from jdof_pipe.segmentation.regions import areas, sort_by_area
from jdof_pipe.segmentation.residual import RATIO, THRESHOLD, static_positions

LOW, HIGH, BELOW = 0.3, 1.0, -3.0   # apparent heights in camera heights (module docstring)
GROUND_Q = 0.05                    # a region's "low" pixels: GROUND_Q <= q < LOW (above the road's noise)
STAND = 0.25                       # standing: low pixels >= STAND x floating ones (module docstring)
GROUND_ROWS = 0.4                  # the ground is fitted on the image's lowest 40 % of rows
GROUND_TOL = 0.15                  # RANSAC inlier: within 15 % of the plane's inverse depth
HORIZON = 0.05                     # no test where g < 5 % of the image's largest g (near the horizon)
VOTE = 5
_ITERS = 200
_SAMPLE = 6000                     # pixels scored per RANSAC plane (all of them at 208x64)


def inverse_depth(flow: np.ndarray, ego: EgoMotion) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel, the inverse depth in frame t (1 / units of ``|t|``) of a static point with this flow,
    and whether the flow is one a static point can make (residual mode would not call it moving:
    residual within :data:`.residual.THRESHOLD` px or :data:`.residual.RATIO` of the parallax).

    flow: ``(H, W, 2)`` float32 px. Returns ``(inv_z, static)``: ``(H, W)`` float32 (0 where the
    flow points at or beyond the focus of expansion) and ``(H, W)`` bool.
    """
    ax, ay, gx, gy, beta, den = static_positions(flow, ego)
    rx, ry = ax - beta * gx, ay - beta * gy
    static = rx * rx + ry * ry <= np.maximum(np.float32(THRESHOLD ** 2), np.float32(RATIO ** 2) * (ax * ax + ay * ay))
    near = 1.0 - np.float32(ego.t[2]) * beta
    inv_z = np.where(near > 1e-6, den * beta / np.maximum(near, np.float32(1e-6)), np.float32(np.inf))
    return inv_z.astype(np.float32), static


def rays(shape: tuple[int, int], K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(rx, ry)``, each ``(H, W)`` float32: the pixel rays ``K^-1 (x, y, 1)`` (no skew)."""
    h, w = shape
    rx = (np.arange(w, dtype=np.float32) - np.float32(K[0, 2])) / np.float32(K[0, 0])
    ry = (np.arange(h, dtype=np.float32) - np.float32(K[1, 2])) / np.float32(K[1, 1])
    return np.broadcast_to(rx[None, :], shape), np.broadcast_to(ry[:, None], shape)


def fit_ground(inv_z: np.ndarray, rx: np.ndarray, ry: np.ndarray, use: np.ndarray,
               seed: int = 0) -> np.ndarray | None:
    """RANSAC fit of ``inv_z = a rx + b ry + c`` over the pixels ``use`` (``(H, W)`` bool).

    Only planes below the camera (``b > 0``: the inverse depth grows downwards) are accepted; the
    plane with the most inliers (within :data:`GROUND_TOL` of its value) among at most
    :data:`_SAMPLE` evenly spaced pixels is refitted by least squares to its inliers among all of
    them. Returns ``(a, b, c)`` float64, or None with fewer than 30 pixels or no plane found.
    Deterministic (a fixed seed).
    """
    ys, xs = np.nonzero(use)
    if ys.size < 30:
        return None
    A = np.stack([rx[ys, xs], ry[ys, xs], np.ones(ys.size, np.float32)], axis=1).astype(np.float64)
    z = inv_z[ys, xs].astype(np.float64)
    sub = np.linspace(0, z.size - 1, min(z.size, _SAMPLE)).astype(np.int64)
    As, zs = A[sub], z[sub]
    rng = np.random.default_rng(seed)
    best, best_n = None, 0
    for _ in range(_ITERS):
        idx = rng.choice(zs.size, 3, replace=False)
        if abs(np.linalg.det(As[idx])) < 1e-12:
            continue
        p = np.linalg.solve(As[idx], zs[idx])
        if p[1] <= 0:
            continue
        n = int(np.count_nonzero(np.abs(zs - As @ p) < GROUND_TOL * np.abs(As @ p)))
        if n > best_n:
            best, best_n = p, n
    if best is None or best_n < 3:
        return None
    pred = A @ best
    inl = np.abs(z - pred) < GROUND_TOL * np.abs(pred)
    return np.linalg.lstsq(A[inl], z[inl], rcond=None)[0]


def apparent_height(flow: np.ndarray, ego: EgoMotion, paper: np.ndarray) -> np.ndarray | None:
    """``q`` per pixel (module docstring), ``(H, W)`` float32; NaN where there is no ground (near or
    above the horizon); None without translation or ground fit. paper: the ``(H, W)`` labels (the
    ground is fitted on label-0 pixels of the lowest rows whose flow a static point can make)."""
    if not np.any(ego.t):
        return None
    h, w = paper.shape
    inv_z, static = inverse_depth(flow, ego)
    rx, ry = rays((h, w), ego.K)
    use = static & (paper == 0) & np.isfinite(inv_z) & (inv_z > 0)
    use[: int(h * (1 - GROUND_ROWS))] = False
    plane = fit_ground(inv_z, rx, ry, use)
    if plane is None:
        return None
    g = (plane[0] * rx + plane[1] * ry + plane[2]).astype(np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(inv_z > 0, 1.0 - g / inv_z, -np.inf).astype(np.float32)
    q[g <= HORIZON * max(float(g.max()), 0.0)] = np.nan
    return q


def standing_regions(paper: np.ndarray, floats: np.ndarray, low: np.ndarray, stand: float) -> np.ndarray:
    """``(256,)`` bool per label of ``paper`` ``(H, W)`` uint8: the regions with at least ``stand``
    times as many ``low`` pixels as ``floats`` pixels (both ``(H, W)`` bool); label 0 never."""
    n_float = np.bincount(paper[floats], minlength=256)
    n_low = np.bincount(paper[low], minlength=256)
    out = n_low >= stand * np.maximum(n_float, 1)
    out[0] = False
    return out


def sinks_back(back: tuple[np.ndarray, EgoMotion], paper: np.ndarray, below: float) -> np.ndarray | None:
    """``(H, W)`` bool: where the flow t -> t-1 (``back = (flow, its ego-motion)``) also reads as
    beyond the ground (``q < below``, NaN counting as not); None where it gives no heights."""
    q = apparent_height(back[0], back[1], paper)
    if q is None:
        return None
    with np.errstate(invalid="ignore"):
        return q < below


def contact_filter(paper: np.ndarray, flow: np.ndarray, ego: EgoMotion, min_area: float,
                   low: float = LOW, high: float = HIGH, below: float = BELOW, stand: float = STAND,
                   back: tuple[np.ndarray, EgoMotion] | None = None) -> np.ndarray:
    """The paper's labels ``(H, W)`` uint8 -> the parts of their regions that float or sink (module
    docstring), ``(H, W)`` uint8, 0 = static, 1..k by decreasing area. flow ``(H, W, 2)`` float32;
    min_area in px of this image. back: the flow t -> t-1 ``(H, W, 2)`` float32 and its fitted
    ego-motion, or None: with it a pixel sinks only where t-1 agrees (module docstring)."""
    q = apparent_height(flow, ego, paper)
    if q is None:
        return paper
    with np.errstate(invalid="ignore"):
        floats = (q >= low) & (q <= high)
        ground = (q >= GROUND_Q) & (q < low)
        sinks = q < below
    if back is not None:
        agree = sinks_back(back, paper, below)
        if agree is not None:
            sinks &= agree
    moving = (floats & ~standing_regions(paper, floats, ground, stand)[paper]) | sinks
    moving = cv2.medianBlur(moving.astype(np.uint8) * np.uint8(255), VOTE) > 0
    kept = np.where(moving, paper, np.uint8(0)).astype(np.uint8)
    area = areas(kept)
    lut = np.where(area >= max(min_area, 1), np.arange(256), 0).astype(np.uint8)
    lut[0] = 0
    out = cv2.LUT(kept, lut)
    primary = np.zeros(256, bool)
    primary[0] = True
    return sort_by_area(out, areas(out), primary=primary)
