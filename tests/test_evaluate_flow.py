"""The evaluate-flow stage on the synthetic Flow 2015 set: predictors with known errors through the
stage (perfect; GT + a constant offset, whose Fl rates are counted by hand from the PNGs), the real
networks and the DIS baseline, and bad datasets."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

from jdof_pipe.data.frames import read_rgb
from jdof_pipe.data.kitti import read_flow_png
from jdof_pipe.errors import UserError
from jdof_pipe.npzio import load_npz
from tests.eval_world import run_stages, write_manifest

OFFSET = np.array([4.0, 0.0], dtype=np.float32)


def _pairs(flow2015: Path) -> list[tuple[str, Path]]:
    return [(f"kitti_flow_{p.name[:6]}", p) for p in sorted((flow2015 / "image_2").glob("*_10.png"))]


class GTFlow:
    """Returns GT occ flow + ``offset`` for each pair, recognising frame t by its pixels."""

    def __init__(self, flow2015: Path, offset: np.ndarray) -> None:
        self.table = {}
        for _, image in _pairs(flow2015):
            flow, _ = read_flow_png(flow2015 / "flow_occ" / image.name)
            self.table[hashlib.sha1(read_rgb(image).tobytes()).hexdigest()] = flow + offset

    def __call__(self, pairs):
        return [self.table[hashlib.sha1(a.tobytes()).hexdigest()] for a, _ in pairs]


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("evf")


def _run(world: Path, params: dict, monkeypatch: pytest.MonkeyPatch | None = None,
         offset: np.ndarray | None = None, name: str = "m"):
    m = write_manifest(world / f"{name}.yaml", {"evaluate-flow": {"params": {"samples_per_part": 2, **params}}})
    if offset is not None:
        assert monkeypatch is not None
        root = run_stages(m, ["synth"])["synth"].entry.path / "flow2015/training"
        fake = GTFlow(root, offset)
        monkeypatch.setattr("jdof_pipe.evaluation.models.flow_predictors",
                            lambda model, device, untrained=False, dis=None, scale=0: {"trained": fake})
    nodes = run_stages(m, ["evaluate-flow"], force=True)
    entry = nodes["evaluate-flow"].entry
    return (json.loads(entry.file("summary.json").read_text()), pq.read_table(entry.file("frames.parquet")).to_pylist(),
            nodes)


def test_perfect_flow_has_no_error(world: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    summary, rows, _ = _run(world, {}, monkeypatch, np.zeros(2, np.float32))
    assert summary["samples"] == 3 and len(rows) == 6  # 3 pairs x (occ, noc)
    for mask in ("occ", "noc"):
        figs = summary["models"]["trained"][mask]
        assert figs["epe"] == 0.0 and figs["fl_all"] == 0.0 and figs["fl_bg"] == 0.0 and figs["fl_fg"] == 0.0
    assert summary["models"]["trained"]["noc"]["n_valid"] < summary["models"]["trained"]["occ"]["n_valid"]


def test_offset_flow_errors_counted_by_hand(world: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    summary, rows, nodes = _run(world, {}, monkeypatch, OFFSET)
    root = nodes["synth"].entry.path / "flow2015/training"
    for mask, folder in (("occ", "flow_occ"), ("noc", "flow_noc")):
        n = {"all": 0, "bg": 0, "fg": 0}
        out = {"all": 0, "bg": 0, "fg": 0}
        for _, image in _pairs(root):
            flow, valid = read_flow_png(root / folder / image.name)
            fg = cv2.imread(str(root / "obj_map" / image.name), cv2.IMREAD_UNCHANGED) > 0
            # EPE is 4 px everywhere: an outlier where 4 > 3 and 4 > 5 % of |GT|, i.e. |GT| < 80 px
            outlier = np.hypot(flow[..., 0], flow[..., 1]) < 80.0
            for name, sel in (("all", valid), ("bg", valid & ~fg), ("fg", valid & fg)):
                n[name] += int(sel.sum())
                out[name] += int((sel & outlier).sum())
        figs = summary["models"]["trained"][mask]
        assert figs["epe"] == pytest.approx(4.0, abs=1e-5)
        assert figs["n_valid"] == n["all"] and n["fg"] > 0
        for name in ("all", "bg", "fg"):
            assert figs[f"fl_{name}"] == pytest.approx(100.0 * out[name] / n[name], rel=1e-12)
    assert {r["key"] for r in rows} == {k for k, _ in _pairs(root)}


def test_networks_and_dis_baseline(world: Path) -> None:
    summary, rows, nodes = _run(world, {"untrained": True, "dis": "medium", "samples": 2}, name="nets")
    models = summary["models"]
    assert set(models) == {"trained", "untrained", "dis"} and len(rows) == 3 * 3 * 2
    root = nodes["synth"].entry.path / "flow2015/training"
    mags = []
    for _, image in _pairs(root):
        flow, valid = read_flow_png(root / "flow_occ" / image.name)
        mags.append(float(np.hypot(flow[..., 0], flow[..., 1])[valid].mean()))
    zero_epe = float(np.mean(mags))  # the EPE a zero flow would get
    # DIS follows the true motion: a sign flip, a u/v swap or misaligned GT would not beat zero flow
    assert models["dis"]["occ"]["epe"] < 0.7 * zero_epe
    for name in ("trained", "untrained"):
        assert np.isfinite(models[name]["occ"]["epe"]) and 0 <= models[name]["occ"]["fl_all"] <= 100
    key = summary["sample_keys"][0]
    s = load_npz(nodes["evaluate-flow"].entry.file(f"samples/{key}.npz"))
    assert s["pred"].shape == s["gt"].shape == (48, 128, 2) and s["image"].shape == (48, 128, 3)
    assert np.isnan(s["epe"][~s["valid"]]).all() and "obj_map" in s
    assert len(summary["sample_keys"]) == 2


def test_dataset_must_be_a_flow_set(world: Path) -> None:
    m = write_manifest(world / "bad.yaml", {"evaluate-flow": {"params": {"dataset": "k"}}},
                       {"k": {"format": "kitti_raw", "root": str(world)}})
    with pytest.raises(UserError, match="kitti_flow2015"):
        run_stages(m, ["evaluate-flow"])


def test_real_kitti_flow_sample(world: Path, real_data: Path) -> None:
    ds = {"kflow": {"format": "kitti_flow2015", "root": str(real_data / "kitti_flow2015")}}
    m = write_manifest(world / "real.yaml", {"evaluate-flow": {"params": {
        "dataset": "kflow", "flow_dir": "flow_gt_occ_or_noc", "samples": 1}}}, ds)
    entry = run_stages(m, ["evaluate-flow"])["evaluate-flow"].entry
    summary = json.loads(entry.file("summary.json").read_text())
    figs = summary["models"]["trained"]
    assert set(figs) == {"occ"}  # no flow_noc folder in the sample
    assert figs["occ"]["n_valid"] == 75_453 and "fl_bg" not in figs["occ"]  # PROVENANCE.md's count; no obj_map
    s = load_npz(entry.file("samples/kitti_flow_000000.npz"))
    assert s["pred"].shape == (375, 1242, 2)  # the working-size flow brought back to the GT size
