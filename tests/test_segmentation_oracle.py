"""Segment ``mode: oracle``: hand-made object maps give the labels by hand; on the synthetic world the
stage's own quality block scores its masks at recall and precision 1; data without GT are refused."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from jdof_pipe.errors import UserError
from jdof_pipe.manifest import load_manifest
from jdof_pipe.npzio import load_npz
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.segmentation.oracle import oracle_labels
from tests.helpers import REG, UPSTREAM, quiet
from tests.test_segment_stage import entries  # noqa: F401  (the fixture: a hand-made shard without GT)
from tests.toy_entries import run_segment


def test_visibly_moving_objects_become_regions_by_area() -> None:
    obj = np.zeros((6, 10), np.int32)
    obj[0, :2] = 3    # moving 10 px, 2 px
    obj[1:3, :] = 5   # moving 5 px, 20 px: the largest
    obj[3, :4] = 7    # moving 2 px: not visibly
    obj[4, :] = 9     # parked: no own motion
    lab = oracle_labels(obj, {3: 10.0, 5: 5.0, 7: 2.0})
    expected = np.zeros_like(lab)
    expected[1:3, :] = 1
    expected[0, :2] = 2
    np.testing.assert_array_equal(lab, expected)
    assert lab.dtype == np.uint8
    assert (oracle_labels(obj, {}) == 0).all()


def test_the_stage_scores_its_oracle_masks_perfect_on_the_synthetic_world(tmp_path) -> None:
    body = {"cache_root": "cache", "seed": 3, "datasets": {"synthetic": {"format": "synth"}},
            "stages": {**{k: UPSTREAM[k] for k in ("synth", "shard")}, "segment": {"params": {"mode": "oracle"}}}}
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(body))
    m = load_manifest(tmp_path / "m.yaml", REG)
    run(m, REG, ["segment"], workers=1, echo=quiet)
    seg = resolve(m, REG, ["segment"])["segment"].entry
    summary = json.loads(seg.file("summary.json").read_text())
    q = summary["quality"]
    assert summary["mode"] == "oracle" and q["frames"] == 4
    assert q["recall"] == 1.0 and q["precision"] == 1.0
    labels = {k: v for p in seg.parts() for k, v in load_npz(seg.file(f"labels/{p}.npz")).items()}
    assert sum(int(v.max() > 0) for v in labels.values()) >= 1  # the tiny world has a visible mover


def test_oracle_mode_without_ground_truth_is_a_user_error(entries) -> None:  # noqa: F811
    folder, flow_e, _, _ = entries
    with pytest.raises(UserError, match="segment mode oracle needs the synthetic world's ground truth") as err:
        run_segment(folder, flow_e, mode="oracle")
    assert "\n" not in str(err.value)
