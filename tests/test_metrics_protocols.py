"""Eigen / benchmark protocols: crop, GT bounds, resize, median scaling, clamp, static/dynamic."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from jdof_pipe.errors import UserError
from jdof_pipe.metrics import (
    DEPTH_KEYS, benchmark_frame_errors, eigen_frame_errors, garg_crop_mask, prepare_frame,
    split_static_dynamic,
)

H, W = 20, 30
# Garg crop of a 20 x 30 map: rows int(0.408 * 20) = 8 .. int(19.84) = 19 (exclusive),
# cols int(0.036 * 30) = 1 .. int(28.92) = 28 (exclusive).
CROP_ROWS, CROP_COLS = (8, 19), (1, 28)
# Four valid pixels inside the crop, and pixels that every Eigen evaluation must ignore.
VALID = {(10, 5): 10.0, (12, 7): 20.0, (14, 9): 30.0, (16, 11): 40.0}
IGNORED = {(9, 3): 80.0,      # in the crop but not < 80
           (11, 4): 1e-3,     # in the crop but not > 1e-3
           (2, 2): 15.0,      # valid depth above the crop (row 2 < 8)
           (18, 29): 15.0,    # right of the crop (col 29 >= 28)
           (19, 10): 15.0}    # below the crop (row 19 is excluded)


def _gt_map() -> np.ndarray:
    gt = np.zeros((H, W))
    for (r, c), d in {**VALID, **IGNORED}.items():
        gt[r, c] = d
    return gt


def _pred_map(far: float = 1000.0) -> np.ndarray:
    """Depth prediction: exact at the valid pixels except a far outlier where gt = 40."""
    pred = np.full((H, W), 3.0)
    for (r, c), d in VALID.items():
        pred[r, c] = d
    pred[16, 11] = far
    return pred


@pytest.mark.parametrize("h, w, rows, cols", [
    # 0.40810811 * 375 = 153.04, 0.99189189 * 375 = 371.96, 0.03594771 * 1242 = 44.65,
    # 0.96405229 * 1242 = 1197.35 -> rows 153..370, cols 44..1196 (KITTI raw size).
    (375, 1242, (153, 371), (44, 1197)),
    # 352 x 1216 (the annotated depth's cropped size): 143.65, 349.15, 43.71, 1172.29.
    (352, 1216, (143, 349), (43, 1172)),
    (H, W, CROP_ROWS, CROP_COLS),
])
def test_garg_crop_indices_truncate_like_monodepth2(h: int, w: int, rows: tuple, cols: tuple) -> None:
    mask = garg_crop_mask(h, w)
    want = np.zeros((h, w), dtype=bool)
    want[rows[0]:rows[1], cols[0]:cols[1]] = True
    assert mask.shape == (h, w)
    assert np.array_equal(mask, want)


def test_half_scale_prediction_gives_zero_error_after_median_scaling() -> None:
    rng = np.random.default_rng(3)
    gt = rng.uniform(2.0, 60.0, size=(H, W))
    inside = garg_crop_mask(H, W)
    gt[inside & (rng.random((H, W)) < 0.2)] = 0.0    # no measurement
    gt[10, 10], gt[11, 11], gt[12, 12] = 85.0, 5e-4, 80.0  # out of range, inside the crop
    out_of_eval = ~inside | (gt <= 1e-3) | (gt >= 80.0)
    pred = gt / 2.0
    pred[out_of_eval] = 500.0                          # garbage where nothing is evaluated
    for pred_is, p in (("depth", pred), ("disparity", 1.0 / pred)):
        errs, ratio = eigen_frame_errors(gt, p, pred_is=pred_is)
        assert ratio == pytest.approx(2.0, rel=1e-12)
        for key in ("abs_rel", "sq_rel", "rmse", "rmse_log"):
            assert errs[key] == pytest.approx(0.0, abs=1e-12), (pred_is, key)
        assert errs["a1"] == 1.0
    # Control: the garbage is there to be excluded; without the crop and bounds it is seen.
    errs, _ = benchmark_frame_errors(gt, pred, pred_is="depth")
    assert errs["abs_rel"] > 0.1


def test_far_outlier_is_clamped_to_80_with_hand_computed_errors() -> None:
    errs, ratio = eigen_frame_errors(_gt_map(), _pred_map(), pred_is="depth")
    # Valid gt [10, 20, 30, 40], pred [10, 20, 30, 1000]: both medians are 25, ratio 1.
    # 1000 clamps to 80, so one pixel of four is off: gt 40, pred 80.
    # abs_rel = (40/40)/4, sq_rel = (1600/40)/4, rmse = sqrt(1600/4), rmse_log = sqrt(ln2^2/4);
    # ratio 2 fails every threshold (2 > 1.953125), so a1 = a2 = a3 = 3/4.
    assert ratio == 1.0
    assert errs["abs_rel"] == pytest.approx(0.25, rel=1e-12)
    assert errs["sq_rel"] == pytest.approx(10.0, rel=1e-12)
    assert errs["rmse"] == pytest.approx(20.0, rel=1e-12)
    assert errs["rmse_log"] == pytest.approx(math.log(2.0) / 2.0, rel=1e-12)
    assert errs["a1"] == errs["a2"] == errs["a3"] == 0.75


def test_low_prediction_is_clamped_to_min_depth() -> None:
    gt = np.zeros((H, W))
    gt[10, 5], gt[12, 7], gt[14, 9] = 1.0, 2.0, 3.0
    pred = np.full((H, W), 7.0)
    pred[10, 5], pred[12, 7], pred[14, 9] = 1e-6, 2.0, 3.0
    errs, ratio = eigen_frame_errors(gt, pred, pred_is="depth", min_depth=0.5)
    # valid gt is min_depth < gt, i.e. all three; medians 2 and 2 -> ratio 1; 1e-6 -> 0.5.
    # abs_rel = (0.5/1)/3, rmse = sqrt(0.25/3), rmse_log = sqrt(ln2^2/3).
    assert ratio == 1.0
    assert errs["abs_rel"] == pytest.approx(0.5 / 3, rel=1e-12)
    assert errs["rmse"] == pytest.approx(math.sqrt(0.25 / 3), rel=1e-12)
    assert errs["rmse_log"] == pytest.approx(math.log(2.0) / math.sqrt(3), rel=1e-12)


def test_max_depth_120_admits_far_gt_and_clamps_at_120() -> None:
    gt = np.zeros((H, W))
    gt[10, 5], gt[12, 7], gt[14, 9] = 10.0, 20.0, 100.0
    pred = np.full((H, W), 3.0)
    pred[10, 5], pred[12, 7], pred[14, 9] = 10.0, 20.0, 1000.0
    errs80, _ = eigen_frame_errors(gt, pred, pred_is="depth")          # gt 100 excluded
    assert errs80["abs_rel"] == 0.0 and errs80["a1"] == 1.0
    errs, ratio = eigen_frame_errors(gt, pred, pred_is="depth", max_depth=120.0)
    # medians 20 and 20; 1000 -> 120 against gt 100: abs_rel = 0.2/3, sq_rel = (400/100)/3,
    # rmse = sqrt(400/3), rmse_log = ln(1.2)/sqrt(3); 1.2 < 1.25 so a1 = 1.
    assert ratio == 1.0
    assert errs["abs_rel"] == pytest.approx(0.2 / 3, rel=1e-12)
    assert errs["sq_rel"] == pytest.approx(4.0 / 3, rel=1e-12)
    assert errs["rmse"] == pytest.approx(math.sqrt(400.0 / 3), rel=1e-12)
    assert errs["rmse_log"] == pytest.approx(math.log(1.2) / math.sqrt(3), rel=1e-12)
    assert errs["a1"] == 1.0


def test_scale_factor_without_median_scaling() -> None:
    gt = _gt_map()
    errs, ratio = eigen_frame_errors(gt, np.where(gt > 0, gt, 1.0), pred_is="depth",
                                     median_scaling=False, scale_factor=2.0)
    # pred = 2 gt on [10, 20, 30, 40]: abs_rel = 1, sq_rel = mean(g) = 25,
    # rmse = sqrt(mean(g^2)) = sqrt(750), rmse_log = ln 2, no pixel within 1.25^3.
    assert ratio == 1.0
    assert errs["abs_rel"] == pytest.approx(1.0, rel=1e-12)
    assert errs["sq_rel"] == pytest.approx(25.0, rel=1e-12)
    assert errs["rmse"] == pytest.approx(math.sqrt(750.0), rel=1e-12)
    assert errs["rmse_log"] == pytest.approx(math.log(2.0), rel=1e-12)
    assert errs["a3"] == 0.0


def test_disparity_is_resized_before_inversion_depth_after() -> None:
    # A (1, 2) prediction resized bilinearly to the (2, 4) GT. cv2's half-pixel centres sample
    # the source at x = -0.25, 0.25, 0.75, 1.25 (clamped at the borders), i.e. weights
    # (1, 0), (0.75, 0.25), (0.25, 0.75), (0, 1) on the two source values.
    gt = np.ones((2, 4))
    disp = np.array([[1.0, 0.25]], dtype=np.float32)                 # depths 1 and 4
    opts = dict(garg_crop=False, bound_gt=False, median_scaling=False, max_depth=80.0)
    by_disp = prepare_frame(gt, disp, pred_is="disparity", **opts).pred
    by_depth = prepare_frame(gt, 1.0 / disp, pred_is="depth", **opts).pred
    want_disp = 1.0 / np.array([1.0, 0.8125, 0.4375, 0.25])
    want_depth = np.array([1.0, 1.75, 3.25, 4.0])
    assert np.allclose(by_disp, np.tile(want_disp, (2, 1)), rtol=1e-12, atol=0)
    assert np.allclose(by_depth, np.tile(want_depth, (2, 1)), rtol=1e-12, atol=0)


def test_split_static_dynamic_shares_one_ratio() -> None:
    gt, pred = _gt_map(), _pred_map()
    labels = np.zeros((H, W), dtype=np.int64)
    labels[16, 11] = 2          # the outlier pixel belongs to a moving region
    labels[9, 3] = 1            # an ignored pixel: dynamic but not evaluated
    out = split_static_dynamic(gt, pred, labels, pred_is="depth")
    whole, _ = eigen_frame_errors(gt, pred, pred_is="depth")
    assert out["all"] == whole and out["ratio"] == 1.0
    assert (out["n_static"], out["n_dynamic"]) == (3, 1)
    assert out["static"]["abs_rel"] == 0.0 and out["static"]["a1"] == 1.0
    # dynamic: gt 40 against the clamped 80 alone.
    dyn = out["dynamic"]
    assert dyn["abs_rel"] == pytest.approx(1.0) and dyn["sq_rel"] == pytest.approx(40.0)
    assert dyn["rmse"] == pytest.approx(40.0) and dyn["rmse_log"] == pytest.approx(math.log(2.0))
    assert dyn["a3"] == 0.0
    # The same mask at half resolution, resized nearest: dst (16, 11) reads src (8, 5).
    half = np.zeros((H // 2, W // 2), dtype=bool)
    half[8, 5] = True
    assert split_static_dynamic(gt, pred, half, pred_is="depth")["dynamic"] == dyn
    none = split_static_dynamic(gt, pred, np.zeros((H, W), dtype=bool), pred_is="depth")
    assert none["dynamic"] is None and none["n_dynamic"] == 0 and none["static"] == whole


@pytest.mark.parametrize("gt, pred, kwargs, words", [
    (np.ones(5), np.ones((2, 2)), {}, "gt_depth must be a non-empty"),
    (-np.ones((H, W)), np.ones((H, W)), {}, ">= 0"),
    (np.full((H, W), 5.0), np.zeros((H, W)), {}, "finite and > 0"),
    (np.zeros((H, W)), np.ones((H, W)), {}, "no valid GT pixel"),
    (np.full((H, W), 5.0), np.ones((H, W)), {"min_depth": 80.0}, "min_depth < max_depth"),
    (np.full((H, W), 5.0), np.ones((H, W)), {"pred_is": "inverse"}, "pred_is"),
])
def test_bad_frames_are_user_errors(gt: np.ndarray, pred: np.ndarray, kwargs: dict, words: str) -> None:
    with pytest.raises(UserError, match=words):
        eigen_frame_errors(gt, pred, sample="frame-7", **kwargs)


def test_real_annotated_gt_benchmark_max_depth(real_data: Path) -> None:
    from jdof_pipe.data.kitti_png import read_depth_png
    path = (real_data / "kitti_depth_selection/val_selection_cropped/groundtruth_depth"
            / "2011_09_26_drive_0002_sync_groundtruth_depth_0000000053_image_02.png")
    gt = read_depth_png(path).astype(np.float64)
    pred = np.where(gt > 0, gt / 3.0, 1.0)
    far = gt > 80.0
    assert far.sum() > 0, "this frame has annotated depths beyond 80 m"
    errs, ratio = benchmark_frame_errors(gt, pred, pred_is="depth", max_depth=120.0)
    assert ratio == pytest.approx(3.0, rel=1e-12)
    assert errs["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    # At 80 m the benchmark keeps all gt > 0 but clamps the prediction: only far pixels err.
    errs80, _ = benchmark_frame_errors(gt, pred, pred_is="depth")
    g = gt[gt > 0]
    assert errs80["abs_rel"] == pytest.approx(np.sum((g[g > 80] - 80.0) / g[g > 80]) / g.size, rel=1e-9)
    assert errs80["a1"] == 1.0
    eig, _ = eigen_frame_errors(gt, pred, pred_is="depth")        # gt < 80 only: exact again
    assert all(eig[k] == pytest.approx(0.0, abs=1e-12) for k in DEPTH_KEYS[:4])
