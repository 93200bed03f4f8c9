"""Textures of the static street: road surface, facades, poles and trees, sky.

Inputs are surface coordinates in metres and per-pixel footprints ``w*`` (see ``noise``); outputs
are linear RGB ``(N, 3)`` float32 in [0, 1]. Lighting is constant and baked in (a fixed factor
per surface orientation), so colour is a function of the surface point alone.
"""

from __future__ import annotations

import numpy as np

from jdof_pipe.data.synth import buildings
from jdof_pipe.data.synth.noise import band, fbm2, fbm3, hash01, mix, pulse, pulse_train
from jdof_pipe.data.synth.raycast import nearest_offset
from jdof_pipe.data.synth.scene import LANE_EDGE, ROAD_HALF, Layout

PAINT = np.array([0.86, 0.86, 0.82], dtype=np.float32)
ASPHALT = np.array([0.30, 0.30, 0.31], dtype=np.float32)
KERB = np.array([0.62, 0.62, 0.60], dtype=np.float32)
PAVING = np.array([0.58, 0.55, 0.51], dtype=np.float32)
GLASS = np.array([0.16, 0.20, 0.26], dtype=np.float32)
FRAME = np.array([0.88, 0.88, 0.86], dtype=np.float32)


def road(s: np.ndarray, d: np.ndarray, ws: np.ndarray, wd: np.ndarray, layout: Layout) -> np.ndarray:
    """Ground colour at road coordinates ``(s, d)``: lanes, parking lanes, kerb, paving, markings."""
    seed, gap = layout.seed, layout.gap
    w = np.maximum(ws, wd)
    ad = np.abs(d)
    rel = nearest_offset(s, layout.intersections)
    in_gap = pulse(rel, -gap, gap, ws)
    grain = fbm2(s, d, w, seed + 3, [(7.0, 0.05), (1.6, 0.05), (0.4, 0.07), (0.1, 0.09), (0.03, 0.10)])
    asphalt = ASPHALT[None, :] * (1.0 + grain)[:, None]
    tile = 0.6
    tile_var = (hash01(seed + 4, np.floor(s / tile).astype(np.int64), np.floor(d / tile).astype(np.int64))
                - 0.5).astype(np.float32) * 0.12 * band(tile, w)
    grout = 1.0 - (1.0 - pulse_train(s, tile, 0.0, 0.04, ws)) * (1.0 - pulse_train(d, tile, 0.0, 0.04, wd))
    paving = PAVING[None, :] * ((1.0 + tile_var + 0.6 * grain) * (1.0 - 0.3 * grout))[:, None]
    kerb = KERB[None, :] * (1.0 + 0.5 * grain)[:, None]
    street = pulse(ad, -1.0, ROAD_HALF, wd)
    kerb_w = pulse(ad, ROAD_HALF, ROAD_HALF + 0.2, wd) * (1.0 - in_gap)
    out = mix(paving, kerb, kerb_w)
    out = mix(out, asphalt, np.clip(street + in_gap * (1.0 - street), 0.0, 1.0))
    lanes = pulse(ad, -1.0, LANE_EDGE, wd)
    paint = (pulse(d, -0.07, 0.07, wd) * pulse_train(s, 9.0, 0.0, 3.0, ws)
             + pulse(ad, LANE_EDGE - 0.15, LANE_EDGE, wd)) * (1.0 - in_gap)
    paint += pulse(ad, LANE_EDGE + 0.2, ROAD_HALF - 0.1, wd) * pulse_train(s, 6.0, 0.0, 0.12, ws) * (1.0 - in_gap)
    zebra = pulse(rel, -gap - 3.5, -gap - 0.5, ws) + pulse(rel, gap + 0.5, gap + 3.5, ws)
    paint += zebra * pulse_train(d, 1.0, 0.0, 0.5, wd) * lanes
    paint += pulse(rel, -0.07, 0.07, ws) * pulse_train(ad, 6.0, 0.0, 2.0, wd) * pulse(ad, ROAD_HALF, 1e9, wd) * in_gap
    wear = 0.8 + 0.2 * fbm2(s, d, w, seed + 5, [(0.5, 1.0)])
    return mix(out, PAINT[None, :], np.clip(paint, 0.0, 1.0) * wear)


def facade(a: np.ndarray, h: np.ndarray, wa: np.ndarray, wh: np.ndarray, seed: int, shade: float) -> np.ndarray:
    """Wall colour at ``a`` (m along the wall) and height ``h`` (m above ground): buildings with
    floors of framed windows, a shop window or door on the ground floor and a cornice."""
    w = np.maximum(wa, wh)
    idx, local, length = buildings.locate(a, seed)
    st, top = buildings.style(idx, seed), buildings.height(idx, seed)
    stucco = fbm2(a, h, w, seed + 7, [(2.5, 0.04), (0.6, 0.04), (0.15, 0.05), (0.04, 0.05)])
    out = st.color * (1.0 + stucco)[:, None]
    cols = np.floor(length / st.column)
    x = local - 0.5 * (length - cols * st.column)          # window grid centred on the building
    in_grid = pulse(x, 0.0, cols * st.column, wa)
    upper = pulse(h, st.floor, top - 0.8, wh) * in_grid
    def grid(extra: float) -> np.ndarray:
        wx = pulse_train(x, st.column, 0.5 * (st.column - st.win_w) - extra, 0.5 * (st.column + st.win_w) + extra, wa)
        wy = pulse_train(h, st.floor, 0.9 - extra, 0.9 + st.win_h + extra, wh)
        return wx * wy * upper
    glass = GLASS[None, :] * (0.7 + 0.6 * st.window_tint)[:, None] + \
        fbm2(a, h, w, seed + 8, [(0.9, 0.10), (0.25, 0.06)])[:, None]
    out = mix(out, FRAME[None, :] * 0.9, grid(0.08))
    out = mix(out, glass, grid(0.0))
    shop = pulse(h, 0.5, 2.6, wh) * pulse(local, 0.6, length - 0.6, wa) * st.shop.astype(np.float32)
    shop *= 1.0 - pulse_train(local, 1.6, 0.0, 0.1, wa)
    door = pulse(h, -1.0, 2.2, wh) * pulse(local, 0.5 * length - 0.6, 0.5 * length + 0.6, wa) * (~st.shop)
    out = mix(out, glass * 0.8, shop)
    out = mix(out, np.array([0.25, 0.18, 0.12], dtype=np.float32)[None, :], door.astype(np.float32))
    dark = pulse(h, top - 0.45, top, wh) * 0.25 + pulse(local, 0.0, 0.12, wa) * 0.3
    return out * ((1.0 - dark) * shade)[:, None]


def pole(p: np.ndarray, w: np.ndarray, seed: int) -> np.ndarray:
    """Painted metal pole; ``p (N, 3)`` relative to its foot."""
    n = fbm3(p, w, seed, [(0.4, 0.06), (0.1, 0.06)], stretch=(1.0, 0.3, 1.0))
    base = pulse(-p[:, 1], -1.0, 0.6, w) * 0.35 + pulse_train(-p[:, 1], 1.5, 0.0, 0.08, w) * 0.2
    return np.array([0.47, 0.48, 0.50], dtype=np.float32)[None, :] * ((1.0 + n) * (1.0 - base))[:, None]


def trunk(p: np.ndarray, w: np.ndarray, seed: int) -> np.ndarray:
    """Bark, stretched vertically; ``p (N, 3)`` relative to the foot of the trunk."""
    n = fbm3(p, w, seed, [(0.25, 0.25), (0.07, 0.2)], stretch=(1.0, 0.25, 1.0))
    return np.array([0.33, 0.25, 0.18], dtype=np.float32)[None, :] * (1.0 + n)[:, None]


def crown(p: np.ndarray, normal: np.ndarray, w: np.ndarray, seed: int) -> np.ndarray:
    """Leaves: strong 3D noise, brighter on top; ``p (N, 3)`` relative to the crown centre."""
    n = fbm3(p, w, seed, [(1.2, 0.35), (0.4, 0.35), (0.13, 0.35)])
    light = 0.75 - 0.25 * normal[:, 1].astype(np.float32)
    return np.array([0.20, 0.36, 0.13], dtype=np.float32)[None, :] * ((1.0 + n) * light)[:, None]


def sky(dirs: np.ndarray, seed: int) -> np.ndarray:
    """Low-texture sky as a function of the world direction ``dirs (N, 3)`` only (it is at infinity)."""
    unit = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    up = np.clip(-unit[:, 1], 0.0, 1.0)
    t = np.sqrt(up).astype(np.float32)
    base = mix(np.array([0.80, 0.84, 0.90], dtype=np.float32)[None, :],
               np.array([0.42, 0.58, 0.85], dtype=np.float32)[None, :], t)
    q = 1.0 / (up + 0.15)
    clouds = fbm2(unit[:, 0] * q, unit[:, 2] * q, np.zeros(len(up)), seed, [(1.5, 0.04), (0.6, 0.03)])
    return base * (1.0 + clouds)[:, None]
