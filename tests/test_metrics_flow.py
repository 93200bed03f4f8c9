"""KITTI flow metrics: outlier rule corner cases, loop references, pooling over images."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from jdof_pipe.errors import UserError
from jdof_pipe.metrics import flow_errors, pool_flow_errors


def _flow(vectors: list[tuple[float, float]]) -> np.ndarray:
    return np.array(vectors, dtype=np.float64).reshape(1, len(vectors), 2)


def test_outlier_rule_corner_cases() -> None:
    gt = _flow([(0, 50), (100, 0), (100, 0), (10, 0), (0, 0), (0, 0)])
    pred = _flow([(0, 53), (104, 0), (105, 0), (14, 0), (3.5, 0), (-200, 900)])
    valid = np.array([[True, True, True, True, True, False]])
    # epe 3 exactly: not > 3 px                              -> inlier
    # epe 4, |gt| 100: 4 < 5 % of 100                        -> inlier
    # epe 5, |gt| 100: 5 is not > 5                          -> inlier
    # epe 4, |gt| 10: 4 > 3 and 4 > 0.5                      -> outlier
    # epe 3.5, |gt| 0: > 3 and > 0 (the devkit's x/0 = inf)  -> outlier
    # the last pixel is not valid and is ignored.
    got = flow_errors(pred, gt, valid)
    assert (got["n_valid"], got["n_outliers"]) == (5, 2)
    assert got["fl_all"] == pytest.approx(40.0)
    assert got["epe"] == pytest.approx((3 + 4 + 5 + 4 + 3.5) / 5, rel=1e-12)


def test_random_flow_matches_loop_reference() -> None:
    rng = np.random.default_rng(11)
    gt = rng.normal(0.0, 20.0, size=(6, 7, 2)).astype(np.float32)
    pred = (gt + rng.normal(0.0, 4.0, size=gt.shape)).astype(np.float32)
    valid = rng.random((6, 7)) < 0.8
    obj = rng.integers(0, 3, size=(6, 7))
    got = flow_errors(pred, gt, valid, obj)

    total, counts = 0.0, {"all": [0, 0], "bg": [0, 0], "fg": [0, 0]}
    for r in range(6):
        for c in range(7):
            if not valid[r, c]:
                continue
            e = math.hypot(float(pred[r, c, 0]) - float(gt[r, c, 0]),
                           float(pred[r, c, 1]) - float(gt[r, c, 1]))
            m = math.hypot(float(gt[r, c, 0]), float(gt[r, c, 1]))
            bad = e > 3.0 and e > 0.05 * m
            total += e
            for part in ("all", "fg" if obj[r, c] > 0 else "bg"):
                counts[part][0] += 1
                counts[part][1] += int(bad)
    assert got["epe"] == pytest.approx(total / counts["all"][0], rel=1e-9)
    assert (got["n_valid"], got["n_outliers"]) == tuple(counts["all"])
    assert 0 < got["n_outliers"] < got["n_valid"]              # both kinds occur
    assert got["fl_all"] == pytest.approx(100.0 * counts["all"][1] / counts["all"][0], rel=1e-12)
    for part in ("bg", "fg"):
        assert (got[f"n_valid_{part}"], got[f"n_outliers_{part}"]) == tuple(counts[part])
        assert got[f"fl_{part}"] == pytest.approx(100.0 * counts[part][1] / counts[part][0])


def test_pooling_differs_from_mean_of_per_image_rates() -> None:
    # Image A: one valid pixel, an outlier with epe 10 (gt 0). Image B: 100 inliers with epe 1.
    a = flow_errors(_flow([(10, 0)]), _flow([(0, 0)]), np.ones((1, 1), bool))
    gt_b = np.full((10, 10, 2), 7.0)
    b = flow_errors(gt_b + np.array([1.0, 0.0]), gt_b, np.ones((10, 10), bool))
    assert (a["fl_all"], b["fl_all"]) == (100.0, 0.0)
    pooled = pool_flow_errors([a, b])
    per_image_mean = (a["fl_all"] + b["fl_all"]) / 2                 # 50 %
    assert pooled["fl_all"] == pytest.approx(100.0 / 101.0)            # 1 outlier of 101 pixels
    assert abs(pooled["fl_all"] - per_image_mean) > 40.0
    assert pooled["epe"] == pytest.approx((10.0 + 1.0) / 2)            # mean of image EPEs
    assert pooled["epe_pixel"] == pytest.approx((10.0 + 100 * 1.0) / 101)  # over all pixels
    assert (pooled["n_images"], pooled["n_valid"], pooled["n_outliers"]) == (2, 101, 1)


def test_fl_bg_fg_pool_by_object_map() -> None:
    gt = _flow([(10, 0), (10, 0), (10, 0), (10, 0)])
    pred = _flow([(20, 0), (10, 0), (20, 0), (10, 0)])                 # outliers at 0 and 2
    valid = np.ones((1, 4), bool)
    one = flow_errors(pred, gt, valid, np.array([[0, 0, 0, 1]]))     # fg: pixel 3 only
    two = flow_errors(pred, gt, valid, np.array([[5, 5, 5, 5]]))     # all foreground
    assert one["fl_bg"] == pytest.approx(200 / 3) and one["fl_fg"] == 0.0
    assert two["fl_bg"] is None and two["fl_fg"] == 50.0
    pooled = pool_flow_errors([one, two])
    assert pooled["fl_bg"] == pytest.approx(100 * 2 / 3)              # 2 of 3 bg pixels
    assert pooled["fl_fg"] == pytest.approx(100 * 2 / 5)              # 0 of 1 + 2 of 4
    plain = flow_errors(pred, gt, valid)
    assert "fl_bg" not in plain
    with pytest.raises(UserError, match="obj_map"):
        pool_flow_errors([one, plain])


def test_non_finite_prediction_outside_valid_is_ignored() -> None:
    pred = _flow([(1, 1), (float("nan"), 0)])
    got = flow_errors(pred, _flow([(1, 1), (0, 0)]), np.array([[True, False]]))
    assert got["epe"] == 0.0 and got["n_valid"] == 1


@pytest.mark.parametrize("pred, gt, valid, words", [
    (np.zeros((2, 3, 2)), np.zeros((2, 4, 2)), np.ones((2, 4), bool), "shape"),
    (np.zeros((2, 3)), np.zeros((2, 3)), np.ones((2, 3), bool), r"\(H, W, 2\)"),
    (np.zeros((2, 3, 2)), np.zeros((2, 3, 2)), np.ones((3, 2), bool), "valid has shape"),
    (np.zeros((2, 3, 2)), np.zeros((2, 3, 2)), np.full((2, 3), 0.5), "boolean"),
    (np.zeros((2, 3, 2)), np.zeros((2, 3, 2)), np.zeros((2, 3), bool), "no valid pixel"),
    (np.full((2, 3, 2), np.inf), np.zeros((2, 3, 2)), np.ones((2, 3), bool), "non-finite"),
])
def test_bad_flow_input_is_a_user_error(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray,
                                        words: str) -> None:
    with pytest.raises(UserError, match=words) as info:
        flow_errors(pred, gt, valid, sample="000007_10")
    assert isinstance(info.value, ValueError) and "000007_10" in str(info.value)


def test_empty_pool_is_a_user_error() -> None:
    with pytest.raises(UserError, match="empty"):
        pool_flow_errors([])


def test_real_kitti_flow_gt_shifted_by_4px(real_data: Path) -> None:
    from jdof_pipe.data.kitti_png import read_flow_png
    gt, valid = read_flow_png(real_data / "kitti_flow2015/training/flow_gt_occ_or_noc/000000_10.png")
    got = flow_errors(gt + np.array([4.0, 0.0], dtype=np.float32), gt, valid)
    # Every valid pixel has epe 4 > 3 px; it is an outlier exactly where 4 > 0.05 |gt|, |gt| < 80.
    mag = np.hypot(gt[..., 0].astype(np.float64), gt[..., 1].astype(np.float64))[valid]
    assert got["n_valid"] == int(valid.sum()) == 75453
    assert got["epe"] == pytest.approx(4.0, rel=1e-12)
    assert got["n_outliers"] == int((mag < 80.0).sum())
    assert 0 < got["n_outliers"] < got["n_valid"]
