"""Motion segmentation against the synthetic world's exact ground truth (issue 5's acceptance, as
issue 18 revised it: a regression guard on DIS instead of the 0.6 IoU bar).

A tiny world is built through the real ``synth`` stage with the demo manifest's car and ego
parameters (fewer drives and frames); the demo manifest's segment mode (and, for the DIS IoU
guard, the paper's) is scored with
``benchmarks/seg_score.py`` on the exact GT flow, on OpenCV DIS flow with the demo's flow
stage settings (``DisFlow.from_params``) and on the bare DIS ``medium`` preset.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from benchmarks.seg_score import STATIC_TARGET, Tally, score_cars, score_world
from jdof_pipe.flow.dis import DisFlow
from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.segmentation.gt_motion import independent_motion, static_flow
from jdof_pipe.segmentation.synth_frames import synth_frames

DEMO = Path(__file__).resolve().parents[1] / "manifests/synthetic-demo.yaml"
TINY = {"drives": 2, "frames_per_drive": 10, "test_drives": 1, "flow2015_pairs": 0, "cityscapes_sequences": 0}


def _quiet(_: str) -> None:
    pass


@pytest.fixture(scope="module")
def demo() -> dict:
    return yaml.safe_load(DEMO.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory, demo: dict) -> Path:
    """A tiny world with the demo's synth params (2 drives x 10 frames), built by the synth stage."""
    tmp = tmp_path_factory.mktemp("segworld")
    params = {**demo["stages"]["synth"]["params"], **TINY}
    m = tmp / "m.yaml"
    m.write_text(yaml.safe_dump({"seed": demo.get("seed", 0), "cache_root": "cache",
                                 "stages": {"synth": {"params": params}}}))
    reg = Registry.from_entry_points()
    man = load_manifest(m, reg)
    run(man, reg, ["synth"], workers=1, echo=_quiet)
    return resolve(man, reg)["synth"].entry.path


@pytest.fixture(scope="module")
def scores(world: Path, demo: dict) -> dict[tuple[str, str], Tally]:
    seg = demo["stages"]["segment"]["params"]
    flow_params = demo["stages"].get("flow", {}).get("params", {})
    dis, preset = DisFlow.from_params(flow_params), DisFlow(flow_params.get("dis_preset", "medium"))
    sources = {"gt": lambda f: f.flow, "dis": lambda f: dis(f.rgb, f.rgb_next),
               "preset": lambda f: preset(f.rgb, f.rgb_next)}
    mode = seg.get("mode", "paper")
    own_K = {"K": True} if mode in ("residual", "hybrid", "contact") else {}  # as the segment stage does
    modes = {"configured": {"mode": mode, "threshold": seg.get("threshold", 0.5), **own_K},
             "paper": {"mode": "paper", "threshold": seg.get("threshold", 0.5)}}  # the IoU guard's mode
    return score_world(world, sources, modes, min_area=seg.get("min_area", 3000))


def test_static_point_flow_reproduces_the_gt_flow_of_the_static_world(world: Path) -> None:
    # K from P_rect_02, T from gt/poses.txt and the GT depth PNG give the GT flow of every static
    # pixel (depth PNG quantisation: 1/256 m); moving cars differ by their own motion
    for f in list(synth_frames(world, drives=1))[:3]:
        static = (f.obj == 0) & (f.depth > 0) & f.valid
        err = np.linalg.norm(static_flow(f.depth, f.T, f.K) - f.flow, axis=2)
        assert static.mean() > 0.5 and np.percentile(err[static], 99) < 0.05
        motion = independent_motion(f.flow, f.depth, f.T, f.K)
        parked = [oid for oid, kind in f.kinds.items() if kind == "parked" and (f.obj == oid).sum() > 50]
        assert all(np.median(motion[f.obj == oid]) < 0.05 for oid in parked)


def test_qualifying_cars_are_the_visible_movers(world: Path) -> None:
    qualified = unqualified = 0
    for f in synth_frames(world, drives=1):
        motion = independent_motion(f.flow, f.depth, f.T, f.K)
        cars = score_cars(np.zeros(f.obj.shape, np.uint8), f.obj, f.moving, motion, f.valid, 3000, 2.0)
        assert all(c.iou == 0.0 for c in cars)  # nothing segmented: every car scores 0
        floor = 3000 * f.obj.size / (352 * 1216)
        for c in cars:
            seen = (f.obj == c.oid) & f.valid
            assert c.area >= floor and c.visible == seen.sum()
            assert c.motion == pytest.approx(float(np.median(motion[seen])) if c.visible else 0.0)
            assert c.qualifies == (c.visible >= floor and c.visible >= 0.5 * c.area and c.motion >= 2.0)
            qualified += c.qualifies
            unqualified += not c.qualifies
    assert qualified > 0 and unqualified > 0  # the criterion separates cars in this world


def test_exact_gt_flow_finds_the_moving_cars(scores: dict[tuple[str, str], Tally]) -> None:
    s = scores[("gt", "configured")].summary()
    assert s["qualifying"] >= 20, s
    assert s["mean_iou"] >= 0.6, s
    assert s["kept"] >= STATIC_TARGET, s


def test_dis_flow_keeps_the_static_background(scores: dict[tuple[str, str], Tally]) -> None:
    s = scores[("dis", "configured")].summary()
    assert s["kept"] >= STATIC_TARGET, s


def test_demo_dis_settings_find_the_cars_the_preset_misses(scores: dict[tuple[str, str], Tally]) -> None:
    # medium at 416 x 128 (8 px patches, half-resolution finest level, mean normalisation) smears
    # the cars' flow into the background: the demo's flow settings find several times more of them
    tuned, preset = scores[("dis", "configured")].summary(), scores[("preset", "configured")].summary()
    assert tuned["mean_iou"] >= preset["mean_iou"] + 0.15, (tuned, preset)
    assert tuned["hit_rate"] >= 2 * preset["hit_rate"] and tuned["hit_rate"] > 0.2, (tuned, preset)


def test_dis_flow_finds_the_moving_cars(scores: dict[tuple[str, str], Tally]) -> None:
    # A regression guard at what the demo's DIS settings reach now (paper mode, 416 x 128): ~0.38 on
    # the demo world, ~0.43 on this 2-drive one. Issue 5 asked for a mean IoU >= 0.6; issue 18
    # withdrew that bar (bare medium ~0.10, exact GT ~0.69 on the demo world). What is left are DIS
    # errors of 1.5-3+ px along the cars' outlines (smearing, occlusions) and on fast near cars,
    # which open the outlines: by the cars' independent motion DIS scores 0.00 / 0.40 / 0.58 at
    # 2-4 / 4-10 / >=10 px (exact GT 0.21 / 0.85 / 0.84); even exact flow on every pixel visible in
    # both frames, occluded pixels filled in, reaches only ~0.63, and the same world at the paper's
    # 1216x352 reaches 0.40 (paper) / 0.55 (hybrid), so 0.6 needs a practically exact two-frame
    # flow (benchmarks/segment_iou.py --by-motion [--size 1216x352 --drives 3]).
    s = scores[("dis", "paper")].summary()
    assert s["mean_iou"] >= 0.38, s
