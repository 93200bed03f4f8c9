"""Mask quality (DESIGN §4): recall and precision of dynamic regions against exact ground truth,
by hand on a tiny label map and through the segment stage on a tiny synthetic world."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pytest import approx
import yaml

from jdof_pipe.data.shard_entry import shard_list
from jdof_pipe.manifest import load_manifest
from jdof_pipe.npzio import load_npz
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.segmentation.gt_motion import independent_motion
from jdof_pipe.segmentation.quality import RANKS, add_counts, bucket_of, frame_counts, quality_summary
from jdof_pipe.segmentation.synth_frames import synth_frames
from stages.flow import STAGE as FLOW
from stages.segment import STAGE as SEGMENT
from stages.shard import STAGE as SHARD
from stages.synth import STAGE as SYNTH
from tests.toy_entries import flow_entry, run_segment


def hand_scene() -> tuple[np.ndarray, np.ndarray, dict[int, float]]:
    """4 x 10 px. Objects: 1 moves 12 px (8 px, 6 in dynamic regions), 2 moves 5 px (4 px, 1 in),
    3 moves 3 px (4 px, 2 in), 4 is parked (4 px, 2 in: false positives); 3 static pixels are
    dynamic too. Dynamic pixels: 6 + 1 + 2 + 2 + 3 = 14."""
    obj = np.zeros((4, 10), np.uint16)
    labels = np.zeros((4, 10), np.uint8)
    obj[0, 0:8] = 1
    labels[0, 0:6] = 1
    obj[1, 0:4], obj[1, 4:8] = 2, 3
    labels[1, 0], labels[1, 4:6] = 2, 3
    obj[2, 0:4] = 4
    labels[2, 0:2] = 1
    labels[2, 4:7] = 4  # static world
    return labels, obj, {1: 12.0, 2: 5.0, 3: 3.0}


def test_recall_and_precision_by_hand() -> None:
    q = quality_summary(frame_counts(*hand_scene()))
    assert q["recall"] == approx((6 + 1) / (8 + 4)) and q["precision"] == approx(7 / 14)
    assert q["recall_all"] == approx(9 / 16) and q["precision_all"] == approx(9 / 14)
    assert q["pixels"] == {"moving": 12, "moving_in_dynamic": 7, "moving_all": 16, "moving_all_in_dynamic": 9,
                           "dynamic": 14}
    b = q["buckets"]
    assert (b[">=10 px"]["recall"], b[">=10 px"]["precision_share"]) == (approx(6 / 8), approx(6 / 14))
    assert (b["4-10 px"]["recall"], b["4-10 px"]["precision_share"]) == (approx(1 / 4), approx(1 / 14))
    assert (b["2-4 px"]["recall"], b["2-4 px"]["precision_share"]) == (approx(2 / 4), approx(2 / 14))
    assert b["<2 px"] == {"objects": 0, "pixels": 0, "in_dynamic": 0, "recall": None, "precision_share": 0.0}
    assert [b[k]["objects"] for k in (">=10 px", "4-10 px", "2-4 px")] == [1, 1, 1]


def test_capped_quality_counts_only_each_samples_largest_regions() -> None:
    # by rank: region 1 holds 6 px of object 1 and 2 parked px, region 2 1 px of object 2, region 3
    # 2 px of object 3 (3 px: not visibly moving), region 4 3 static px; 12 visibly moving px
    counts = frame_counts(*hand_scene())
    assert counts["ranks"]["dynamic_px"][:5] == [8, 1, 2, 3, 0]
    assert counts["ranks"]["visible_in_dynamic"][:5] == [6, 1, 0, 0, 0]
    capped = quality_summary(add_counts(counts, counts))["capped"]   # two frames: same ratios
    assert capped["1"] == {"recall": approx(6 / 12), "precision": approx(6 / 8)}
    assert capped["2"] == {"recall": approx(7 / 12), "precision": approx(7 / 9)}
    assert capped["3"] == {"recall": approx(7 / 12), "precision": approx(7 / 11)}
    assert capped["4"] == {"recall": approx(7 / 12), "precision": approx(7 / 14)}  # all regions: the headline


def test_regions_beyond_the_last_rank_pool_into_it() -> None:
    labels = np.arange(1, 13, dtype=np.uint8).reshape(1, 12)      # 12 one-pixel regions
    obj = np.ones((1, 12), np.uint16)
    counts = frame_counts(labels, obj, {1: 6.0})
    assert counts["ranks"]["dynamic_px"] == [1] * (RANKS - 1) + [12 - RANKS + 1]
    assert quality_summary(counts)["capped"][str(RANKS - 1)]["recall"] == approx((RANKS - 1) / 12)


def test_counts_add_over_frames_and_absent_objects_are_skipped() -> None:
    labels, obj, motion = hand_scene()
    one = frame_counts(labels, obj, {**motion, 9: 30.0})  # object 9 is not in this frame
    two = add_counts(one, frame_counts(labels, obj, motion))
    assert two["frames"] == 2 and two["dynamic_px"] == 28
    assert two["buckets"][">=10 px"] == {"objects": 2, "pixels": 16, "in_dynamic": 12}
    assert quality_summary(two)["recall"] == approx(7 / 12)  # ratios unchanged


def test_nothing_moving_and_nothing_dynamic_give_no_ratios() -> None:
    q = quality_summary(frame_counts(np.zeros((3, 3), np.uint8), np.zeros((3, 3), np.uint16), {}))
    assert q["recall"] is None and q["precision"] is None and q["pixels"]["dynamic"] == 0


@pytest.mark.parametrize("motion, bucket", [(0.0, "<2 px"), (1.99, "<2 px"), (2.0, "2-4 px"), (4.0, "4-10 px"),
                                            (9.9, "4-10 px"), (10.0, ">=10 px"), (250.0, ">=10 px")])
def test_buckets_are_half_open(motion: float, bucket: str) -> None:
    assert bucket_of(motion) == bucket


REG = Registry({s.name: s for s in (SYNTH, SHARD, FLOW, SEGMENT)})
WORLD = {"synth": {"params": {"width": 128, "height": 48, "drives": 2, "frames_per_drive": 6, "flow2015_pairs": 0,
                              "cityscapes_sequences": 0, "test_drives": 1, "oncoming_cars": 3, "crossing_cars": 2}},
         "shard": {"params": {"width": 128, "height": 48, "samples_per_shard": 3}},  # 4 triplets in 2 parts
         "segment": {"params": {"min_area": 0}}}


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("quality-world")
    path = folder / "m.yaml"
    path.write_text(yaml.safe_dump({"cache_root": "cache", "seed": 1, "datasets": {"synthetic": {"format": "synth"}},
                                    "stages": WORLD}))
    m = load_manifest(path, REG)
    run(m, REG, ["segment"], workers=1, echo=lambda _: None)
    return resolve(m, REG)


def _expected_counts(nodes) -> dict:
    """The summary's pixel counts recomputed from the label npz files and the world's GT files."""
    gt = {(f.drive, f.t): f for f in synth_frames(nodes["synth"].entry.path)}
    triplets = json.loads(nodes["shard"].entry.file("shards.json").read_text())
    seg = nodes["segment"].entry
    moving = moving_in = dynamic = 0
    for part in seg.parts():
        for key, labels in load_npz(seg.file(f"labels/{part}.npz")).items():
            drive, frame, _ = key.rsplit("_", 2)
            f = gt[(drive, int(frame))]
            own = independent_motion(f.flow, f.depth, f.T, f.K)
            dynamic += int((labels > 0).sum())
            for oid in f.moving:
                o = f.obj == oid
                seen = o & f.valid
                if o.any() and np.median(own[seen] if seen.any() else own[o]) >= 4.0:
                    moving += int(o.sum())
                    moving_in += int((o & (labels > 0)).sum())
    assert sum(t["count"] for t in triplets) == 4
    return {"moving": moving, "moving_in_dynamic": moving_in, "dynamic": dynamic}


def test_segment_stage_reports_quality_on_the_synthetic_world(world) -> None:
    summary = json.loads(world["segment"].entry.file("summary.json").read_text())
    q = summary["quality"]
    assert q is not None and "quality_reason" not in summary
    assert q["frames"] == 4 and q["samples_without_gt"] == 0
    expected = _expected_counts(world)
    assert expected["moving"] > 0 and expected["dynamic"] > 0  # the world has visibly moving cars
    assert {k: q["pixels"][k] for k in expected} == expected
    assert q["recall"] == pytest.approx(expected["moving_in_dynamic"] / expected["moving"])
    assert q["precision"] == pytest.approx(expected["moving_in_dynamic"] / expected["dynamic"])
    buckets = q["buckets"]
    assert sum(b["pixels"] for b in buckets.values()) == q["pixels"]["moving_all"]
    assert sum(b["precision_share"] for b in buckets.values()) == pytest.approx(q["precision_all"])
    # the parts' counts add up to the summary (sharded parts, reduced in finalize)
    parts = [json.loads(world["segment"].entry.file(f"quality/{p}.json").read_text())
             for p in world["segment"].entry.parts()]
    assert len(parts) == 2 and sum(p["counts"]["dynamic_px"] for p in parts) == q["pixels"]["dynamic"]


def test_exact_flow_scores_better_than_dis(world, tmp_path: Path) -> None:
    # the same shards with the world's exact GT flow as the flow entry: the paper's segmentation
    # then finds most visibly moving pixels and little else (the DIS medium preset at 128 x 48, far less)
    gt = {f"{f.drive}_{f.t:010d}_l": f.flow for f in synth_frames(world["synth"].entry.path)}
    shards = world["shard"].entry
    flows = {r["part"]: {k: gt[k] for k in r["keys"]} for r in shard_list(shards)}
    seg = run_segment(tmp_path, flow_entry(shards.root, shards, flows, key="exact"), min_area=0)
    exact = json.loads(seg.file("summary.json").read_text())["quality"]
    dis = json.loads(world["segment"].entry.file("summary.json").read_text())["quality"]
    assert exact["pixels"]["moving"] == dis["pixels"]["moving"]  # same GT, same objects
    assert exact["recall"] >= 0.5 and exact["precision"] >= 0.8, exact
    assert exact["recall"] > dis["recall"] + 0.3, (exact, dis)


def test_pixels_of_no_region_are_not_dynamic() -> None:
    """Label 255 (unconfirmed: ignore) on a moving object counts neither as a hit nor as dynamic."""
    from jdof_pipe.segmentation.regions import IGNORE

    labels, obj, motion = hand_scene()
    base = quality_summary(frame_counts(labels, obj, motion))
    ignored = labels.copy()
    ignored[labels == 0] = IGNORE                                     # the static region, now in no region
    q = quality_summary(frame_counts(ignored, obj, motion))
    assert q["pixels"] == base["pixels"] and q["recall"] == base["recall"]
    assert q["ranks"] == base["ranks"]
