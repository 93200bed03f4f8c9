"""DIS flow (``jdof_pipe.flow.dis``) and the ``flow`` stage's DIS options: known motions of
synthetic textures, the override checks, and cache keys that stay put when no option is set."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from jdof_pipe.cache.keys import cache_key
from jdof_pipe.errors import UserError
from jdof_pipe.flow.dis import OPTIONS, DisFlow, stage_options
from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve

DEMO = Path(__file__).resolve().parents[1] / "manifests/synthetic-demo.yaml"
H, W = 128, 416


def _texture(rng: np.random.Generator, h: int, w: int, sigma: float) -> np.ndarray:
    """Blurred uniform noise stretched to 25..225: ``(h, w)`` uint8, textured at every pixel."""
    n = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), sigma)
    return ((n - n.min()) / (n.max() - n.min()) * 200 + 25).astype(np.uint8)


def _scene(bg_shift: int, box_shift: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames t, t+1 ``(H, W, 3)`` uint8 of a textured background moving ``bg_shift`` px right and
    a textured 40 x 24 px box at (150, 60) moving ``box_shift`` px right, and the exact flow
    ``(H, W, 2)`` of frame t."""
    rng = np.random.default_rng(0)
    bg, box = _texture(rng, H, W + 40, 2.0), _texture(rng, 24, 40, 1.5)

    def frame(bx: int, x: int) -> np.ndarray:
        img = bg[:, 20 - bx:20 - bx + W].copy()
        img[60:84, x:x + 40] = box
        return np.repeat(img[..., None], 3, axis=2)

    flow = np.zeros((H, W, 2), np.float32)
    flow[..., 0] = bg_shift
    flow[60:84, 150:190, 0] = box_shift
    return frame(0, 150), frame(bg_shift, 150 + box_shift), flow


@pytest.fixture(scope="module")
def demo_options() -> dict:
    flow = yaml.safe_load(DEMO.read_text(encoding="utf-8"))["stages"]["flow"]["params"]
    return stage_options(flow)


def test_translation_is_recovered_with_the_preset_and_the_demo_options(demo_options: dict) -> None:
    a, b, gt = _scene(3, 3)  # everything moves 3 px: one global translation
    for dis in (DisFlow("medium"), DisFlow("medium", **demo_options)):
        err = np.linalg.norm(dis(a, b) - gt, axis=2)[8:-8, 8:-8]
        assert np.median(err) < 0.05 and np.percentile(err, 95) < 0.3


def test_demo_options_track_a_small_fast_object_the_preset_loses(demo_options: dict) -> None:
    # the synthetic demo's failure in miniature: a car-sized box moving 10 px more than the background
    a, b, gt = _scene(2, 12)
    box = (slice(60, 84), slice(150, 190))
    preset = np.linalg.norm(DisFlow("medium")(a, b) - gt, axis=2)
    tuned = np.linalg.norm(DisFlow("medium", **demo_options)(a, b) - gt, axis=2)
    assert np.median(preset[box]) > 5.0  # medium gives the box about the background's flow
    assert np.median(tuned[box]) < 0.5 and (tuned[box] < 1.0).mean() > 0.8
    assert np.median(tuned[8:-8, 8:-8][gt[8:-8, 8:-8, 0] == 2]) < 0.05  # the background stays right


def test_options_are_applied_and_none_keeps_the_preset() -> None:
    dis = DisFlow("medium", finest_scale=0, patch_size=4, patch_stride=1, iterations=7, refine_iterations=0,
                  refine_alpha=3.0, refine_gamma=2.0, refine_delta=1.0, mean_normalization=False)
    raw = dis._dis
    got = (raw.getFinestScale(), raw.getPatchSize(), raw.getPatchStride(), raw.getGradientDescentIterations(),
           raw.getVariationalRefinementIterations(), raw.getVariationalRefinementAlpha(),
           raw.getVariationalRefinementGamma(), raw.getVariationalRefinementDelta(), raw.getUseMeanNormalization())
    assert got == (0, 4, 1, 7, 0, 3.0, 2.0, 1.0, False)
    ref = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    plain = DisFlow("medium", patch_size=None)._dis
    assert (plain.getPatchSize(), plain.getFinestScale()) == (ref.getPatchSize(), ref.getFinestScale())
    assert set(OPTIONS) == {"finest_scale", "patch_size", "patch_stride", "iterations", "refine_iterations",
                            "refine_alpha", "refine_gamma", "refine_delta", "mean_normalization"}


@pytest.mark.parametrize("options, words", [
    ({"patch_size": 4, "patch_stride": 5}, "patch_stride (5) must not exceed patch_size (4)"),
    ({"patch_size": 0}, "patch_size"),
    ({"mean_normalization": 1}, "mean_normalization"),
    ({"refine_alpha": "x"}, "refine_alpha"),
    ({"finest": 0}, "unknown option 'finest'"),
])
def test_bad_options_raise_a_user_error_naming_them(options: dict, words: str) -> None:
    with pytest.raises(UserError, match=words.replace("(", r"\(").replace(")", r"\)")):
        DisFlow("medium", **options)


def _flow_node(tmp_path: Path, flow_params: dict):
    demo = yaml.safe_load(DEMO.read_text(encoding="utf-8"))
    stages = {k: demo["stages"][k] for k in ("synth", "shard")}
    stages["flow"] = {"params": flow_params}
    m = tmp_path / "m.yaml"
    m.write_text(yaml.safe_dump({"cache_root": "cache", "datasets": demo["datasets"], "stages": stages}))
    reg = Registry.from_entry_points()
    return resolve(load_manifest(m, reg), reg)["flow"]


def test_unset_options_leave_the_flow_key_as_before(tmp_path: Path, demo_options: dict) -> None:
    plain = _flow_node(tmp_path, {"source": "dis", "dis_preset": "medium"})
    explicit_null = _flow_node(tmp_path, {"source": "dis", "dis_preset": "medium", "dis_patch_size": None})
    # the key the stage had before the options existed: its keyed params without any dis_<option>
    old = {k: v for k, v in plain.stage.keyed_params(plain.params).items() if k.removeprefix("dis_") not in OPTIONS}
    assert plain.key == explicit_null.key == cache_key("flow", plain.stage.version, old, plain.input_keys, {})
    tuned = _flow_node(tmp_path, {"source": "dis", "dis_preset": "medium", **{f"dis_{k}": v for k, v in
                                                                              demo_options.items()}})
    other = _flow_node(tmp_path, {"source": "dis", "dis_preset": "medium", "dis_patch_size": 6})
    assert len({plain.key, tuned.key, other.key}) == 3


def test_a_bad_option_combination_fails_at_plan_time_naming_the_manifest(tmp_path: Path) -> None:
    with pytest.raises(UserError, match=r"m\.yaml.*patch_stride \(6\) must not exceed patch_size \(4\)"):
        _flow_node(tmp_path, {"source": "dis", "dis_patch_size": 4, "dis_patch_stride": 6})
