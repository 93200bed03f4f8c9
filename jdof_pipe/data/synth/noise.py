"""Texture primitives: integer hashing, value noise and box-filtered patterns.

Everything here is a pure function of surface coordinates (metres) and an integer seed, so a
surface point has the same colour in every frame. A ``w`` argument is the pixel's footprint along
the same coordinate (metres per pixel): patterns are box-filtered over it and noise octaves finer
than the footprint fade out, which is what a pixel integrating radiance over its area does and
what keeps distant texture from aliasing. Shapes: any broadcastable arrays, ``(N,)`` in practice.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

_M1 = np.uint32(0x9E3779B1)
_M2 = np.uint32(0x7FEB352D)
_M3 = np.uint32(0x846CA68B)
_S15, _S16 = np.uint32(15), np.uint32(16)


def _mix(h: np.ndarray) -> np.ndarray:
    """A 32-bit integer finaliser (xor-shift-multiply): every input bit affects every output bit."""
    h = h ^ (h >> _S16)
    h = h * _M2
    h = h ^ (h >> _S15)
    h = h * _M3
    return h ^ (h >> _S16)


def _mix_int(h: int) -> int:
    """:func:`_mix` on a Python int (no numpy scalar overflow warnings)."""
    h &= 0xFFFFFFFF
    h ^= h >> 16
    h = (h * 0x7FEB352D) & 0xFFFFFFFF
    h ^= h >> 15
    h = (h * 0x846CA68B) & 0xFFFFFFFF
    return h ^ (h >> 16)


def hash_u32(seed: int, *ints: np.ndarray | int) -> np.ndarray:
    """Hash integer lattice coordinates (any int arrays, negative allowed) to uint32 ``(...)``."""
    shape = np.broadcast_shapes(*(np.shape(a) for a in ints)) if ints else ()
    h = np.full(shape, _mix_int(int(seed)), dtype=np.uint32)
    with np.errstate(over="ignore"):  # wrap-around is the point (numpy scalars would warn)
        for a in ints:
            a32 = (np.asarray(a, dtype=np.int64) & 0xFFFFFFFF).astype(np.uint32)
            h = _mix(h ^ (a32 * _M1))
    return h


def hash01(seed: int, *ints: np.ndarray | int) -> np.ndarray:
    """Uniform float64 in [0, 1) from integer coordinates."""
    return hash_u32(seed, *ints).astype(np.float64) * (1.0 / 2.0**32)


def _fade(t: np.ndarray) -> np.ndarray:
    return t * t * (3.0 - 2.0 * t)


_P = (np.uint32(0x9E3779B1), np.uint32(0x85EBCA77), np.uint32(0xC2B2AE3D))
_S8 = np.uint32(8)


def _lattice(c: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Floor of ``c``, its fraction (faded, float32) and the hashed lattice terms of the floor
    and floor + 1 along ``axis``."""
    f = np.floor(c)
    i = (f.astype(np.int64) & 0xFFFFFFFF).astype(np.uint32)
    with np.errstate(over="ignore"):
        a0 = i * _P[axis]
        a1 = a0 + _P[axis]
    return _fade((c - f).astype(np.float32)), a0, a1


def _corner(h: np.ndarray) -> np.ndarray:
    """Lattice term xor -> uniform float32 in [0, 1)."""
    with np.errstate(over="ignore"):
        return (_mix(h) >> _S8).astype(np.float32) * np.float32(2.0**-24)


def value_noise2(x: np.ndarray, y: np.ndarray, seed: int) -> np.ndarray:
    """Smooth 2D value noise in [-1, 1] with unit lattice spacing (float32)."""
    tx, x0, x1 = _lattice(x, 0)
    ty, y0, y1 = _lattice(y, 1)
    s = np.uint32(_mix_int(seed))
    y0, y1 = y0 ^ s, y1 ^ s
    h00, h10, h01, h11 = _corner(x0 ^ y0), _corner(x1 ^ y0), _corner(x0 ^ y1), _corner(x1 ^ y1)
    a = h00 + (h10 - h00) * tx
    b = h01 + (h11 - h01) * tx
    return (a + (b - a) * ty) * 2.0 - 1.0


def value_noise3(x: np.ndarray, y: np.ndarray, z: np.ndarray, seed: int) -> np.ndarray:
    """Smooth 3D value noise in [-1, 1] with unit lattice spacing (float32)."""
    (tx, x0, x1), (ty, y0, y1), (tz, z0, z1) = _lattice(x, 0), _lattice(y, 1), _lattice(z, 2)
    s = np.uint32(_mix_int(seed))
    z0, z1 = z0 ^ s, z1 ^ s
    out = np.zeros(tx.shape, dtype=np.float32)
    for xa, wx in ((x0, 1.0 - tx), (x1, tx)):
        for ya, wy in ((y0, 1.0 - ty), (y1, ty)):
            xy = xa ^ ya
            out += wx * wy * ((1.0 - tz) * _corner(xy ^ z0) + tz * _corner(xy ^ z1))
    return out * 2.0 - 1.0


def band(wavelength: float, w: np.ndarray) -> np.ndarray:
    """Weight of a pattern of this wavelength under footprint ``w``: 1 when it spans >= 3 pixels,
    0 when it is finer than one pixel (its box-filtered average is then ~0)."""
    return np.clip((wavelength / np.maximum(w, 1e-9) - 1.0) * 0.5, 0.0, 1.0).astype(np.float32)


def fbm2(x: np.ndarray, y: np.ndarray, w: np.ndarray, seed: int,
         octaves: Sequence[tuple[float, float]]) -> np.ndarray:
    """Sum of value-noise octaves ``(wavelength m, amplitude)``, each faded by :func:`band`.

    Octaves that no pixel resolves are skipped; sparse ones are evaluated only where resolved.
    """
    out = np.zeros(np.shape(x), dtype=np.float32)
    for k, (lam, amp) in enumerate(octaves):
        wgt = band(lam, w) * np.float32(amp)
        idx = np.flatnonzero(wgt)
        if idx.size == 0:
            continue
        if idx.size == out.size:
            out += wgt * value_noise2(x / lam, y / lam, seed + 101 * k)
        else:
            out[idx] += wgt[idx] * value_noise2(x[idx] / lam, y[idx] / lam, seed + 101 * k)
    return out


def fbm3(p: np.ndarray, w: np.ndarray, seed: int, octaves: Sequence[tuple[float, float]],
         stretch: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> np.ndarray:
    """3D version of :func:`fbm2` on points ``p (N, 3)``; ``stretch`` scales each axis first."""
    q = p * np.asarray(stretch, dtype=np.float64)
    out = np.zeros(len(p), dtype=np.float32)
    for k, (lam, amp) in enumerate(octaves):
        wgt = band(lam, w) * np.float32(amp)
        idx = np.flatnonzero(wgt)
        if idx.size:
            qq = q[idx] / lam
            out[idx] += wgt[idx] * value_noise3(qq[:, 0], qq[:, 1], qq[:, 2], seed + 101 * k)
    return out


def pulse(x: np.ndarray, a: float | np.ndarray, b: float | np.ndarray, w: np.ndarray) -> np.ndarray:
    """Fraction of the box ``[x - w/2, x + w/2]`` inside ``[a, b]`` (a box-filtered step pair)."""
    w = np.maximum(w, 1e-6)
    return ((np.clip(x + 0.5 * w, a, b) - np.clip(x - 0.5 * w, a, b)) / w).astype(np.float32)


def pulse_train(x: np.ndarray, period: float | np.ndarray, a: float | np.ndarray,
                b: float | np.ndarray, w: np.ndarray) -> np.ndarray:
    """Box-filtered coverage of the periodic intervals ``[a + nP, b + nP]`` (``0 <= a < b <= P``).

    Exact for any footprint: it integrates the square wave, so a footprint of many periods gives
    the duty cycle ``(b - a) / P``.
    """
    w = np.maximum(w, 1e-6)

    def integral(t: np.ndarray) -> np.ndarray:
        n = np.floor(t / period)
        return n * (b - a) + np.clip(t - n * period, a, b) - a

    return ((integral(x + 0.5 * w) - integral(x - 0.5 * w)) / w).astype(np.float32)


def disk(dist: np.ndarray, radius: float | np.ndarray, w: np.ndarray) -> np.ndarray:
    """Box-filtered coverage of a disk edge at ``radius`` for a point at ``dist`` from its centre."""
    return np.clip((radius - dist) / np.maximum(w, 1e-6) + 0.5, 0.0, 1.0).astype(np.float32)


def mix(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Per-pixel blend of colours ``a, b (N, 3) or (3,)`` by coverage ``t (N,)``."""
    t = t[:, None]
    return a * (1.0 - t) + b * t
