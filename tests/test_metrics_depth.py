"""Depth metrics: against loop references and hand-computed values; bad input is a UserError."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jdof_pipe.errors import UserError
from jdof_pipe.metrics import DEPTH_KEYS, depth_errors, mean_errors


def _reference(gt: list[float], pred: list[float]) -> dict[str, float]:
    """The definitions written out as plain Python loops over floats."""
    n = len(gt)
    abs_rel = sq_rel = sq = sq_log = 0.0
    hits = [0, 0, 0]
    for g, p in zip(gt, pred):
        abs_rel += abs(g - p) / g
        sq_rel += (g - p) * (g - p) / g
        sq += (g - p) * (g - p)
        sq_log += (math.log(g) - math.log(p)) ** 2
        ratio = max(g / p, p / g)
        for k in range(3):
            if ratio < 1.25 ** (k + 1):
                hits[k] += 1
    return {"abs_rel": abs_rel / n, "sq_rel": sq_rel / n, "rmse": math.sqrt(sq / n),
            "rmse_log": math.sqrt(sq_log / n), "a1": hits[0] / n, "a2": hits[1] / n,
            "a3": hits[2] / n}


def test_random_data_matches_loop_reference_in_float64() -> None:
    rng = np.random.default_rng(7)
    gt = rng.uniform(0.5, 80.0, size=300).astype(np.float32)
    pred = (gt * np.exp(rng.normal(0.0, 0.3, size=300))).astype(np.float32)
    got = depth_errors(gt, pred)
    # float32 inputs, float64 arithmetic: a float32 computation would miss 1e-9 by far.
    want = _reference([float(x) for x in gt], [float(x) for x in pred])
    assert set(got) == set(DEPTH_KEYS)
    for key in DEPTH_KEYS:
        assert got[key] == pytest.approx(want[key], rel=1e-9, abs=0.0), key
    assert 0.0 < got["a1"] < got["a2"] < got["a3"] < 1.0  # the data exercises every threshold


def test_three_element_hand_example() -> None:
    # gt = [1, 2, 4], pred = [2, 2, 2]: diffs -1, 0, 2; ratios max(g/p, p/g) = 2, 1, 2.
    # abs_rel = (1/1 + 0 + 2/4) / 3 = 0.5;  sq_rel = (1/1 + 0 + 4/4) / 3 = 2/3
    # rmse = sqrt((1 + 0 + 4) / 3) = sqrt(5/3);  rmse_log = sqrt((ln2^2 + 0 + ln2^2) / 3)
    # 2 >= 1.25, 1.5625, 1.953125, so only the middle pixel is within every threshold.
    got = depth_errors(np.array([1.0, 2.0, 4.0]), np.array([2.0, 2.0, 2.0]))
    assert got["abs_rel"] == pytest.approx(0.5, rel=1e-12)
    assert got["sq_rel"] == pytest.approx(2.0 / 3.0, rel=1e-12)
    assert got["rmse"] == pytest.approx(math.sqrt(5.0 / 3.0), rel=1e-12)
    assert got["rmse_log"] == pytest.approx(math.log(2.0) * math.sqrt(2.0 / 3.0), rel=1e-12)
    assert got["a1"] == got["a2"] == got["a3"] == pytest.approx(1.0 / 3.0, rel=1e-12)


def test_accuracy_thresholds_are_strict_and_symmetric() -> None:
    # ratios exactly 1.25, 1.25^2, 1.25^3 (all exact in binary) and 1; the first once as p/g,
    # once as g/p. A ratio equal to the threshold does not count.
    gt = np.array([1.0, 1.0, 1.0, 1.0, 1.25])
    pred = np.array([1.25, 1.5625, 1.953125, 1.0, 1.0])
    got = depth_errors(gt, pred)
    assert got["a1"] == pytest.approx(1 / 5)
    assert got["a2"] == pytest.approx(3 / 5)
    assert got["a3"] == pytest.approx(4 / 5)


@pytest.mark.parametrize("gt, pred, words", [
    ([1.0, 2.0], [1.0, 2.0, 3.0], "shape"),
    ([], [], "empty"),
    ([1.0, 0.0], [1.0, 1.0], "gt must be finite and > 0"),
    ([1.0, 2.0], [1.0, -2.0], "pred must be finite and > 0"),
    ([1.0, float("nan")], [1.0, 1.0], "gt must be finite"),
    ([1.0, 2.0], [1.0, float("inf")], "pred must be finite"),
])
def test_bad_input_is_a_user_error_naming_the_sample(gt: list, pred: list, words: str) -> None:
    with pytest.raises(UserError, match=words) as info:
        depth_errors(np.array(gt), np.array(pred), sample="drive_0002/0000000053")
    assert isinstance(info.value, ValueError)
    assert "drive_0002/0000000053" in str(info.value)


def test_mean_errors_is_the_per_key_mean() -> None:
    a = depth_errors([1.0, 2.0, 4.0], [2.0, 2.0, 2.0])
    b = depth_errors([1.0, 1.0], [1.0, 1.0])
    got = mean_errors([a, b])
    for key in DEPTH_KEYS:
        assert got[key] == pytest.approx((a[key] + b[key]) / 2, rel=1e-12)
    assert got["abs_rel"] == pytest.approx(0.25)  # (0.5 + 0) / 2


def test_mean_errors_rejects_empty_and_mismatched_lists() -> None:
    with pytest.raises(UserError, match="empty"):
        mean_errors([])
    with pytest.raises(UserError, match="keys"):
        mean_errors([{"abs_rel": 1.0}, {"rmse": 1.0}])
