"""The analytic driving scene of ``tests/scenes.py``: its flow against closed forms."""

from __future__ import annotations

import numpy as np

from tests.scenes import Box, make_scene


def test_road_flow_matches_closed_form() -> None:
    # road point below the centre: Z = f h / (v - cy); after moving forward by d it is seen at
    # v' - cy = f h / (Z - d); u stays at cx on the centre column
    s = make_scene(h=64, w=128, forward=1.0)
    f, cy, cx = s.K[0, 0], s.K[1, 2], int(s.K[0, 2])
    v = 60
    z = f * 1.65 / (v - cy)
    assert s.flow[v, cx, 0] == 0.0
    np.testing.assert_allclose(s.flow[v, cx, 1], f * 1.65 / (z - 1.0) + cy - v, rtol=1e-5)


def test_box_flow_and_mask() -> None:
    # a box moving with the camera (same forward step) keeps its pixels: zero flow on it
    box = Box(-1.0, 1.0, -1.0, 1.0, 10.0, move=(0.0, 0.0, 1.0))
    s = make_scene(h=64, w=128, boxes=(box,))
    m = s.masks[0]
    f = s.K[0, 0]
    assert m.sum() == _centred_box_area(f, 10.0, 2.0, 2.0)
    assert np.abs(s.flow[m]).max() < 1e-4
    assert np.abs(s.flow[~m]).max() > 0.1


def _centred_box_area(f: float, z: float, width: float, height: float) -> int:
    """Pixel count of a centred box: integer pixel centres within +-(f * size / 2 / z) of the centre."""
    half_w, half_h = f * width / 2 / z, f * height / 2 / z
    return int((2 * np.floor(half_w) + 1) * (2 * np.floor(half_h) + 1))
