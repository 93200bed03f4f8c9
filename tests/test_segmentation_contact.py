"""``segment_motion(mode="contact")``: apparent heights from flow + ego-motion + the fitted ground."""

from __future__ import annotations

import numpy as np
import pytest

from jdof_pipe.errors import UserError
from jdof_pipe.segmentation import segment_motion
from jdof_pipe.segmentation.contact import apparent_height, contact_filter
from jdof_pipe.segmentation.egomotion import fit_egomotion
from jdof_pipe.segmentation.segment import effective_min_area
from tests.scenes import OVERTAKING, Box, Scene, assert_valid_labels, make_scene

CAM_H = 1.65
ONCOMING = Box(-3.5, -1.5, 0.15, CAM_H, 14.0, move=(0.0, 0.0, -1.0))   # closes at our speed: k = 2
LEAD = Box(0.6, 2.6, 0.2, CAM_H, 12.0, move=(0.0, 0.0, 1.0))          # keeps our speed: no parallax
PARKED = Box(3.5, 5.5, 0.15, CAM_H, 9.0)                               # static, on the road
NEAR_PARKED = Box(2.0, 4.0, 0.15, CAM_H, 6.0)                          # static, on the road, 6 m
SIGN = Box(-1.2, 1.2, -1.5, -0.3, 7.0)                                 # static, 1.95-3.15 m up


@pytest.fixture(scope="module")
def street() -> Scene:
    return make_scene(h=128, w=416, boxes=(ONCOMING, LEAD, PARKED), cam_h=CAM_H)


def _bottom(mask: np.ndarray) -> np.ndarray:
    rows = np.nonzero(mask.any(axis=1))[0]
    return mask & (np.arange(mask.shape[0])[:, None] >= rows.max() - 1)


def _top(mask: np.ndarray) -> np.ndarray:
    rows = np.nonzero(mask.any(axis=1))[0]
    return mask & (np.arange(mask.shape[0])[:, None] <= rows.min() + 1)


def test_apparent_height_is_the_height_of_static_points(street: Scene) -> None:
    ego = fit_egomotion(street.flow, street.K)
    q = apparent_height(street.flow, ego, np.zeros(street.flow.shape[:2], np.uint8))
    oncoming, lead, parked = street.masks
    road = np.zeros_like(lead)
    road[100:, 150:260] = True                                       # (the facades meet it further out)
    assert not (road & np.any(street.masks, axis=0)).any()
    assert np.nanmax(np.abs(q[road])) < 0.03                        # the road is the ground
    assert abs(np.nanmedian(q[_bottom(parked)])) < 0.05             # wheels on the road
    top = (CAM_H - PARKED.y0) / CAM_H                                # 0.909: its roof's real height
    # (0.855: the RANSAC plane's 15 % tolerance lets the facades' lowest pixels tilt it a little)
    assert np.nanmedian(q[_top(parked)]) == pytest.approx(top, abs=0.07)
    # k = 2: the oncoming car looks twice as near, its wheels float at 1 - 1/k
    assert np.nanmedian(q[_bottom(oncoming)]) == pytest.approx(0.5, abs=0.03)
    assert (q[lead] < -3.0).all()                                   # far beyond the road under it
    assert np.isnan(q[:40]).all()                                   # above the horizon: no ground


def test_contact_keeps_the_oncoming_car_and_drops_a_static_sign() -> None:
    s = make_scene(h=128, w=416, boxes=(ONCOMING, SIGN), cam_h=CAM_H)
    oncoming, sign = s.masks
    paper = segment_motion(s.flow, mode="paper", K=s.K)
    # the paper's edge method outlines both: any flow discontinuity does
    assert ((paper > 0) & oncoming).sum() > 0.9 * oncoming.sum()
    assert ((paper > 0) & sign).sum() > 0.9 * sign.sum()
    labels = segment_motion(s.flow, mode="contact", K=s.K)
    assert_valid_labels(labels, s.flow.shape[:2])
    assert ((labels > 0) & oncoming).sum() > 0.9 * oncoming.sum()
    assert ((labels > 0) & sign).sum() < 0.05 * sign.sum()          # 1.2-1.9 camera heights up
    assert ((labels > 0) & ~oncoming).sum() < 0.1 * oncoming.sum()


def test_contact_drops_a_region_that_stands_on_the_ground() -> None:
    s = make_scene(h=128, w=416, boxes=(ONCOMING, NEAR_PARKED), cam_h=CAM_H)
    oncoming, parked = s.masks
    paper = segment_motion(s.flow, mode="paper", K=s.K)
    assert ((paper > 0) & parked).sum() > 0.9 * parked.sum()         # a depth edge: outlined
    ego, area = fit_egomotion(s.flow, s.K), effective_min_area(s.flow.shape)
    # its roof and doors stand 0.3-0.9 camera heights up, as an oncoming car's body seems to:
    # the pixel test alone keeps most of it ...
    pixels_only = contact_filter(paper, s.flow, ego, area, stand=np.inf)
    assert ((pixels_only > 0) & parked).sum() > 0.5 * parked.sum()
    # ... but its region also holds its lower part, down to the road, and a floating car's does not
    labels = contact_filter(paper, s.flow, ego, area)
    assert ((labels > 0) & parked).sum() == 0
    assert ((labels > 0) & oncoming).sum() > 0.9 * oncoming.sum()


def test_contact_without_translation_returns_the_paper_regions() -> None:
    s = make_scene(h=128, w=416, boxes=(Box(-3.5, -1.5, 0.15, CAM_H, 14.0, move=(0.5, 0.0, 0.0)),),
                   forward=0.0, yaw=0.01, cam_h=CAM_H)
    paper = segment_motion(s.flow, mode="paper", K=s.K)
    assert paper.max() >= 1
    np.testing.assert_array_equal(segment_motion(s.flow, mode="contact", K=s.K), paper)


def test_with_the_flow_to_t_minus_1_a_point_beyond_the_ground_must_be_one_there_too() -> None:
    """Where a static point leaves the view, DIS has nothing to match in t+1 and its flow may point
    towards the focus of expansion: beyond the ground, like a car ahead at our speed. In t-1 the
    static point reads as static, and a car that overtakes us still as beyond the ground."""
    fwd = make_scene(h=128, w=416, boxes=(OVERTAKING,), cam_h=CAM_H)
    o = OVERTAKING
    back = make_scene(h=128, w=416, boxes=(Box(o.x0, o.x1, o.y0, o.y1, o.z, move=tuple(-m for m in o.move)),),
                      forward=-1.0, cam_h=CAM_H).flow                # t -> t-1: the camera and the car go back
    (car,) = fwd.masks
    flow = fwd.flow.copy()
    facade = np.zeros(car.shape, bool)
    facade[72:100, 5:50] = True                                      # the left facade, below the horizon
    assert not (facade & car).any()
    flow[facade] *= -0.3                                             # towards the focus of expansion
    alone = segment_motion(flow, mode="contact", K=fwd.K)
    assert ((alone > 0) & facade).sum() > 0.9 * facade.sum()         # forward only: "moving"
    assert ((alone > 0) & car).sum() > 0.9 * car.sum()
    labels = segment_motion(flow, mode="contact", K=fwd.K, flow_back=back)
    assert_valid_labels(labels, flow.shape[:2])
    assert ((labels > 0) & facade).sum() == 0                        # t-1 sees it static
    assert ((labels > 0) & car).sum() > 0.9 * car.sum()            # towards the focus of expansion in t-1 too
    with pytest.raises(UserError, match="flow_back must be an array of the flow's shape"):
        segment_motion(flow, mode="contact", K=fwd.K, flow_back=back[:-1])
    with pytest.raises(UserError, match="flow_back alone for mode 'contact'"):
        segment_motion(flow, mode="paper", flow_back=back)


def test_unconfirmed_ignore_puts_the_dropped_regions_in_no_region() -> None:
    """The paper's edge method outlines the static sign; the contact test drops it. With
    ``unconfirmed="ignore"`` its pixels get label 255 instead of joining the static region, and
    everything else is labelled as with ``"static"``."""
    from jdof_pipe.segmentation.regions import IGNORE

    s = make_scene(h=128, w=416, boxes=(ONCOMING, SIGN), cam_h=CAM_H)
    oncoming, sign = s.masks
    paper = segment_motion(s.flow, mode="paper", K=s.K)
    static = segment_motion(s.flow, mode="contact", K=s.K)
    ignore = segment_motion(s.flow, mode="contact", K=s.K, unconfirmed="ignore")
    dropped = (paper > 0) & (static == 0)
    assert (ignore[sign] == IGNORE).mean() > 0.9                     # the sign: in no region
    assert ((ignore > 0) & (ignore != IGNORE) & oncoming).sum() > 0.9 * oncoming.sum()
    np.testing.assert_array_equal(ignore == IGNORE, dropped)          # exactly what contact dropped
    np.testing.assert_array_equal(np.where(ignore == IGNORE, 0, ignore), static)
    assert (ignore[paper == 0] != IGNORE).all()                       # the primary region stays static


@pytest.mark.parametrize("mode, value", [("paper", "ignore"), ("rigid", "ignore"), ("contact", "maybe")])
def test_unconfirmed_is_a_contact_mode_choice(mode: str, value: str) -> None:
    s = make_scene(h=64, w=208, boxes=(ONCOMING,), cam_h=CAM_H)
    with pytest.raises(UserError, match="unconfirmed must be one of"):
        segment_motion(s.flow, mode=mode, K=s.K, unconfirmed=value, rigid=s.flow)
