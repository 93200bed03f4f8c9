"""TensorBoard events (issue 22 item 2): train logs every loss term, learning rate and the probe per
step and images of depth, flow and masks at each refresh; flow-pretrain logs its loss terms; the
events sit beside metrics.csv under the entry and `tensorboard --logdir <cache>/train` finds them."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.backend.event_processing.plugin_event_multiplexer import EventMultiplexer

from jdof_pipe.errors import UserError
from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.train.metrics_log import LOSS_TERMS
from jdof_pipe.train.tensorboard_log import EVENTS
from reliability.compare import comparable, events_digest
from tests.helpers import STAGE_NETS, UPSTREAM, quiet

REG = Registry.from_entry_points()
TRAIN = {"epochs": 2, "batch_size": 2, "refresh_every": 1, "num_workers": 0, "device": "cpu",
         "models": STAGE_NETS, "probe_samples": 2}


def _manifest(folder: Path, cache: str, **train: object) -> Path:
    m = folder / f"{cache}.yaml"
    m.write_text(yaml.safe_dump({
        "cache_root": cache, "seed": 3, "deterministic": True, "datasets": {"synthetic": {"format": "synth"}},
        "stages": {**UPSTREAM, "train": {"params": {**TRAIN, **train}},
                   "flow-pretrain": {"params": {"models": STAGE_NETS, "epochs": 1, "batch_size": 2,
                                                "device": "cpu"}}}}))
    return m


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict:
    folder = tmp_path_factory.mktemp("tb")
    out = {}
    for cache in ("a", "b"):
        man = load_manifest(_manifest(folder, cache), REG)
        run(man, REG, ["train", "flow-pretrain"], workers=1, echo=quiet)
        out[cache] = resolve(man, REG)
    return {"folder": folder, "nodes": out}


def _events(folder: Path) -> EventAccumulator:
    acc = EventAccumulator(str(folder), size_guidance={"scalars": 0, "images": 0})
    acc.Reload()
    return acc


def test_train_events_hold_every_term_the_probe_and_refresh_images(runs: dict) -> None:
    entry = runs["nodes"]["a"]["train"].entry
    assert EVENTS in entry.files()
    assert not entry.file("work/tb").exists()  # moved under the entry once complete
    acc = _events(entry.file("tb"))
    tags = acc.Tags()
    for term in (*LOSS_TERMS, "lr_depth", "lr_pose", "lr_flow", "samples_per_s"):
        assert [e.step for e in acc.Scalars(term)] == [1, 2, 3, 4], term  # 2 epochs of 2 steps
    rows = (entry.file("metrics.csv").read_text().splitlines()[1:])
    assert len(rows) == 4
    assert {"probe/ph", "probe/total"} <= set(tags["scalars"])
    assert [e.step for e in acc.Scalars("probe/total")] == [0, 4]  # before and after training
    for name in ("frame", "depth", "flow", "masks"):
        images = acc.Images(f"refresh/{name}")
        assert [e.step for e in images] == [2] and images[0].width > 0  # the refresh before epoch 1


def test_logdir_of_the_stage_finds_each_run_and_flow_pretrain_logs_too(runs: dict) -> None:
    cache = runs["folder"] / "a"
    mux = EventMultiplexer()
    mux.AddRunsFromDirectory(str(cache / "train"))
    mux.Reload()
    key = runs["nodes"]["a"]["train"].key
    assert list(mux.Runs()) == [f"{key}/tb"]
    pre = runs["nodes"]["a"]["flow-pretrain"].entry
    acc = _events(pre.file("tb"))
    assert "flow-pretrain/loss" in acc.Tags()["scalars"] and len(acc.Scalars("flow-pretrain/loss")) >= 1


def test_events_of_two_identical_runs_compare_equal(runs: dict) -> None:
    a, b = (runs["nodes"][c]["train"].entry for c in ("a", "b"))
    for e in (a, b):  # one file under a name free of time, host and pid: a rebuilt entry replaces it
        assert [r for r in e.files() if r.startswith("tb/")] == [EVENTS]
    assert comparable(a)["tb/"] == comparable(b)["tb/"]
    assert events_digest(a.file(EVENTS)) == events_digest(b.file(EVENTS))


def test_off_writes_none_and_on_without_the_package_is_one_error(runs: dict, monkeypatch) -> None:
    import jdof_pipe.train.tensorboard_log as tbl

    assert tbl.wanted("off", "x") is False
    monkeypatch.setattr(tbl, "available", lambda: False)
    assert tbl.wanted("auto", "x") is False
    with pytest.raises(UserError, match=r"jdof-pipe\[tensorboard\]"):
        tbl.wanted("on", "stages.train.params")
    man = load_manifest(_manifest(runs["folder"], "a", tensorboard="off", epochs=1), REG)
    run(man, REG, ["train"], workers=1, echo=quiet)
    entry = resolve(man, REG)["train"].entry
    assert entry.is_complete() and not [r for r in entry.files() if r.startswith("tb/")]
