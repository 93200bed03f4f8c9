"""The evaluate-depth stage on the synthetic world: predictors with known errors through the stage's
own code path (perfect, scaled, wrong on moving cars), the Eigen protocol's valid pixels, the
untrained baseline rebuilt from the run's seed, the saved samples."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Callable

import numpy as np
import pyarrow.parquet as pq
import pytest

from jdof_pipe.evaluation.gt_entry import with_image_paths

from jdof_pipe.cache.entry import Entry
from jdof_pipe.data.frames import read_rgb
from jdof_pipe.data.kitti import read_depth_png
from jdof_pipe.errors import UserError
from jdof_pipe.evaluation.trained import trained_model
from jdof_pipe.metrics import DEPTH_KEYS, benchmark_frame_errors, garg_crop_mask
from jdof_pipe.npzio import load_npz
from jdof_pipe.predict import DepthPredictor
from tests.eval_world import run_stages, tiny_config, tiny_nets, write_manifest

SKY = 200.0  # depth given where the dense GT has none (sky)


def _hash(img: np.ndarray) -> str:
    return hashlib.sha1(img.tobytes()).hexdigest()


class GTPredictor:
    """Returns the disparity of ``transform(dense GT depth, moving mask)`` for each frame it is shown,
    recognising the frame by its pixels (as a network would only see them)."""

    def __init__(self, gt_entry: Entry, transform: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> None:
        self.table: dict[str, np.ndarray] = {}
        masks: dict[str, np.ndarray] = {}
        for part in gt_entry.parts():
            masks.update(load_npz(gt_entry.file(f"masks/{part}.npz")))
        for r in with_image_paths(gt_entry, pq.read_table(gt_entry.file("index.parquet")).to_pylist()):
            image = Path(r["image"])
            dense = read_depth_png(image.parents[2] / "proj_depth/groundtruth/image_02" / image.name)
            depth = np.where(dense > 0, transform(dense, masks[r["key"]].astype(bool)), SKY)
            self.table[_hash(read_rgb(image))] = (1.0 / depth).astype(np.float32)

    def __call__(self, images: list[np.ndarray]) -> list[np.ndarray]:
        return [self.table[_hash(img)] for img in images]


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("evd")


def _evaluate(world: Path, monkeypatch: pytest.MonkeyPatch | None, gt: dict, ev: dict,
              transform: Callable | None = None, name: str = "m") -> tuple[dict, list[dict], dict]:
    m = write_manifest(world / f"{name}.yaml", {"export-gt": {"params": gt}, "evaluate-depth": {"params": ev}},
                       synth={"calib_one_based": True})
    if transform is not None:
        assert monkeypatch is not None
        gt_entry = run_stages(m, ["export-gt"])["export-gt"].entry
        fake = GTPredictor(gt_entry, transform)
        monkeypatch.setattr("jdof_pipe.evaluation.models.depth_predictors",
                            lambda model, device, untrained=False: {"trained": fake})
    nodes = run_stages(m, ["evaluate-depth"], force=True)
    entry = nodes["evaluate-depth"].entry
    rows = pq.read_table(entry.file("frames.parquet")).to_pylist()
    return json.loads(entry.file("summary.json").read_text()), rows, nodes


BENCH = {"protocol": "benchmark"}
FAR = {"max_depth": 300.0}  # the synthetic GT reaches 255 m: no clamp of a correct prediction


def test_perfect_predictor_has_zero_error(world: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    summary, rows, _ = _evaluate(world, monkeypatch, BENCH, FAR, lambda d, m: d)
    assert summary["protocol"]["name"] == "benchmark" and summary["frames"] == 3
    assert len(rows) == 6 and {r["model"] for r in rows} == {"trained", "constant"}  # constant: on by default
    trained = summary["models"]["trained"]
    for part in ("all", "static", "dynamic"):
        errs = trained[part]
        assert max(errs[k] for k in ("abs_rel", "sq_rel", "rmse", "rmse_log")) < 1e-5  # float32 disparity
        assert errs["a1"] == errs["a2"] == errs["a3"] == 1.0
    assert trained["ratio_median"] == pytest.approx(1.0, abs=1e-6)
    assert all(r["n_dynamic"] > 0 and r["n_static"] > 0 for r in rows)


def test_scaled_predictor_with_and_without_median_scaling(world: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    summary, _, _ = _evaluate(world, monkeypatch, BENCH, FAR, lambda d, m: 2.0 * d)
    assert summary["models"]["trained"]["all"]["abs_rel"] < 1e-6
    assert summary["models"]["trained"]["ratio_median"] == pytest.approx(0.5, rel=1e-6)

    summary, rows, nodes = _evaluate(world, monkeypatch, BENCH, {"median_scaling": False}, lambda d, m: 2.0 * d)
    expected = []
    for r in with_image_paths(nodes["export-gt"].entry, pq.read_table(nodes["export-gt"].entry.file("index.parquet")).to_pylist()):
        image = Path(r["image"])
        g = read_depth_png(image.parents[2] / "proj_depth/groundtruth/image_02" / image.name).astype(np.float64)
        g = g[g > 0]  # benchmark: every GT pixel, no upper bound on the GT
        p = np.clip(2.0 * g, 1e-3, 80.0)  # the clamp to [min_depth, max_depth]
        expected.append({"abs_rel": np.mean(np.abs(g - p) / g), "rmse": np.sqrt(np.mean((g - p) ** 2)),
                         "a1": np.mean(np.maximum(g / p, p / g) < 1.25)})
    mean = summary["models"]["trained"]["all"]
    for k in ("abs_rel", "rmse", "a1"):
        assert mean[k] == pytest.approx(np.mean([e[k] for e in expected]), rel=1e-5)
    assert 0.9 < mean["abs_rel"] <= 1.0  # 1.0 exactly were it not for the clamp of far pixels


def test_constant_depth_scores_each_frames_gt_median(world: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    summary, rows, nodes = _evaluate(world, monkeypatch, BENCH, {"max_depth": 20.0}, lambda d, m: d)
    expected = []
    for r in with_image_paths(nodes["export-gt"].entry, pq.read_table(nodes["export-gt"].entry.file("index.parquet")).to_pylist()):
        image = Path(r["image"])
        g = read_depth_png(image.parents[2] / "proj_depth/groundtruth/image_02" / image.name).astype(np.float64)
        g = g[g > 0]  # benchmark: every GT pixel
        p = np.clip(np.median(g), 1e-3, 20.0)  # median scaling of a constant, then the clamp
        expected.append({"abs_rel": np.mean(np.abs(g - p) / g), "rmse": np.sqrt(np.mean((g - p) ** 2)),
                         "a1": np.mean(np.maximum(g / p, p / g) < 1.25)})
    const = summary["models"]["constant"]["all"]
    for k in ("abs_rel", "rmse", "a1"):
        assert const[k] == pytest.approx(np.mean([e[k] for e in expected]), rel=1e-5)
    assert const["abs_rel"] > 0.2  # a real floor: far from the (clamped) GT predictor's
    assert summary["trained_beats_constant"]["abs_rel"] and summary["trained_beats_constant"]["a1"]
    assert sorted({r["model"] for r in rows}) == ["constant", "trained"]
    # no constant row without median scaling (a constant has no scale), nor when switched off
    for ev in ({"median_scaling": False}, {"constant": False}):
        summary, rows, _ = _evaluate(world, monkeypatch, BENCH, ev, lambda d, m: d)
        assert set(summary["models"]) == {"trained"} and "trained_beats_constant" not in summary


def test_error_only_on_moving_cars_shows_in_dynamic(world: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    summary, rows, _ = _evaluate(world, monkeypatch, BENCH, {"median_scaling": False, **FAR},
                                 lambda d, m: np.where(m, 1.5 * d, d))
    t = summary["models"]["trained"]
    assert t["static"]["abs_rel"] < 1e-6 and t["static"]["a1"] == 1.0
    assert t["dynamic"]["abs_rel"] == pytest.approx(0.5, rel=1e-5)
    assert t["dynamic"]["a1"] == 0.0 and t["dynamic"]["a2"] == 1.0  # 1.5 is in [1.25, 1.5625)
    for r in rows:
        assert r["abs_rel"] == pytest.approx(0.5 * r["n_dynamic"] / r["n_valid"], rel=1e-5)


def test_eigen_protocol_masks_crops_and_bounds(world: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    eigen = {"protocol": "eigen"}
    summary, rows, nodes = _evaluate(world, monkeypatch, eigen, {"max_depth": 20.0}, lambda d, m: d)
    assert summary["protocol"] == {"name": "eigen", "min_depth": 0.001, "max_depth": 20.0, "garg_crop": True,
                                   "median_scaling": True}
    gt_entry = nodes["export-gt"].entry
    velo: dict[str, np.ndarray] = {}
    for part in gt_entry.parts():
        velo.update(load_npz(gt_entry.file(f"gt/{part}.npz")))
    for r in rows:
        g = velo[r["key"]]
        expect = (g > 1e-3) & (g < 20.0) & garg_crop_mask(*g.shape)
        assert r["n_valid"] == int(expect.sum()) < int((g > 0).sum())
    # dense camera-z depth against velodyne x (~0.24 m further): small errors, not zero
    assert 0.0 < summary["models"]["trained"]["all"]["abs_rel"] < 0.05


def test_untrained_baseline_is_the_seeded_initial_net(world: Path) -> None:
    summary, rows, nodes = _evaluate(world, None, BENCH, {"untrained": True, "samples": 2}, name="nets")
    assert set(summary["models"]) == {"trained", "untrained", "constant"} and len(rows) == 9
    assert summary["models"]["trained"]["all"] != summary["models"]["untrained"]["all"]
    assert set(summary["trained_beats_untrained"]) == set(summary["trained_beats_constant"]) == set(DEPTH_KEYS)
    # rebuild the untrained net by hand: manifest seed 3 + train seed_offset 0, the tiny config
    cfg = tiny_config()
    predictor = DepthPredictor(tiny_nets(3).depth.eval(), cfg.min_depth, cfg.max_depth, (128, 48),
                               __import__("torch").device("cpu"))
    gt_entry = nodes["export-gt"].entry
    index = with_image_paths(gt_entry, pq.read_table(gt_entry.file("index.parquet")).to_pylist())
    gt = load_npz(gt_entry.file(f"gt/{index[0]['part']}.npz"))[index[0]["key"]]
    (disp,) = predictor([read_rgb(index[0]["image"])])
    errors, ratio = benchmark_frame_errors(gt, disp)
    row = next(r for r in rows if r["key"] == index[0]["key"] and r["model"] == "untrained")
    for k in DEPTH_KEYS:
        assert row[k] == pytest.approx(errors[k], rel=1e-6)
    assert row["ratio"] == pytest.approx(ratio, rel=1e-6)
    # the report's samples: the first two GT frames, arrays at the GT size
    entry = nodes["evaluate-depth"].entry
    assert summary["samples"] == [r["key"] for r in index[:2]]
    s = load_npz(entry.file(f"samples/{index[0]['key']}.npz"))
    assert s["image"].shape == (48, 128, 3) and s["pred"].shape == s["gt"].shape == s["error"].shape == (48, 128)
    assert np.isnan(s["error"][~s["valid"]]).all() and np.isfinite(s["error"][s["valid"]]).all()
    assert s["dynamic"].any()


def test_working_size_comes_from_the_shards(world: Path, tmp_path: Path) -> None:
    nodes = run_stages(write_manifest(world / "nets.yaml", {}, synth={"calib_one_based": True}), ["train"])
    model = trained_model(nodes["train"].entry, 3)
    assert model.size == (128, 48) and model.seed == 3
    assert trained_model(nodes["train"].entry, 3, 64, 32).size == (64, 32)
    with pytest.raises(UserError, match="width and height"):
        trained_model(nodes["train"].entry, 3, 64, None)
    lonely = Entry(tmp_path, "train", "k")
    lonely.path.mkdir(parents=True)
    (lonely.path / "checkpoint.pt").write_bytes(b"x")
    (lonely.path / "meta.json").write_text(json.dumps({"params": {}, "inputs": {}, "parts": []}))
    with pytest.raises(UserError, match="working size"):
        trained_model(lonely, 0)


def test_real_depth_selection_frame(world: Path, real_data: Path) -> None:
    ds = {"sel": {"format": "kitti_depth_selection", "root": str(real_data / "kitti_depth_selection")}}
    m = write_manifest(world / "real.yaml", {"export-gt": {"params": {"protocol": "depth_selection", "dataset": "sel"}},
                                             "evaluate-depth": {"params": {"samples": 1}}}, ds,
                       synth={"calib_one_based": True})
    nodes = run_stages(m, ["evaluate-depth"])
    summary = json.loads(nodes["evaluate-depth"].entry.file("summary.json").read_text())
    assert summary["protocol"]["name"] == "benchmark" and not summary["protocol"]["garg_crop"]
    row, const = pq.read_table(nodes["evaluate-depth"].entry.file("frames.parquet")).to_pylist()
    assert (row["model"], const["model"], const["n_valid"]) == ("trained", "constant", row["n_valid"])
    gt = read_depth_png(real_data / "kitti_depth_selection/val_selection_cropped/groundtruth_depth/"
                        "2011_09_26_drive_0002_sync_groundtruth_depth_0000000053_image_02.png")
    assert row["n_valid"] == int((gt > 0).sum()) and not row["has_mask"] and row["static_abs_rel"] is None
    s = load_npz(nodes["evaluate-depth"].entry.file(f"samples/{row['key']}.npz"))
    assert s["pred"].shape == gt.shape == (352, 1216)  # the 128x48 prediction brought to the GT size


def test_beats_treats_abs_rel_as_an_error_and_the_accuracies_as_scores() -> None:
    from jdof_pipe.evaluation.summary import beats

    worse = {"abs_rel": 0.40, "sq_rel": 4.0, "rmse": 10.0, "rmse_log": 0.5, "a1": 0.30, "a2": 0.50, "a3": 0.70}
    higher_errors = {**worse, "abs_rel": 0.45, "rmse": 9.0, "a1": 0.35, "a2": 0.45}
    won = beats({"trained": {"all": higher_errors}, "untrained": {"all": worse}}, "trained", "untrained")
    assert won == {"abs_rel": False, "sq_rel": False, "rmse": True, "rmse_log": False,
                   "a1": True, "a2": False, "a3": False}
