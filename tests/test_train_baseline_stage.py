"""``train-baseline``: monodepth2 at train's budget on the same shards, scored by evaluate-depth."""

from __future__ import annotations

from pathlib import Path

import yaml

from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve


def _manifest(tmp_path: Path, stages: dict) -> Path:
    body = {"name": "t", "seed": 0, "datasets": {"synthetic": {"format": "synth"}},
            "stages": {"synth": {"params": {"drives": 2}},
                       "shard": {"params": {"dataset": "synthetic", "split": "demo/train_files.txt"}},
                       "export-gt": {"params": {"protocol": "benchmark", "dataset": "synthetic",
                                                "split": "demo/test_files.txt"}},
                       **stages}}
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(body))
    return path


def test_baseline_takes_trains_params_but_not_its_method(tmp_path: Path) -> None:
    reg = Registry.from_entry_points()
    m = load_manifest(_manifest(tmp_path, {
        "train": {"params": {"method": "paper", "epochs": 3, "lr_depth": 5e-4, "automask": True}},
        "train-baseline": {"params": {"epochs": 2}},
        "evaluate-depth": {}}), reg, cache_root=tmp_path / "c")
    nodes = resolve(m, reg)
    base, train = nodes["train-baseline"], nodes["train"]
    assert base.params["method"] == "monodepth2" and train.params["method"] == "paper"
    assert base.params["lr_depth"] == 5e-4 and base.params["automask"] is True  # inherited
    assert base.params["epochs"] == 2 and train.params["epochs"] == 3           # its own section wins
    assert base.input_keys["shards"] == train.input_keys["shards"]
    assert "masks" not in base.input_keys
    ev = nodes["evaluate-depth"]
    assert ev.input_keys["baseline"] == base.key and ev.input_keys["model"] == train.key


def test_evaluate_depth_has_no_baseline_without_the_stage(tmp_path: Path) -> None:
    reg = Registry.from_entry_points()
    m = load_manifest(_manifest(tmp_path, {"train": {"params": {"method": "paper"}}, "evaluate-depth": {}}),
                      reg, cache_root=tmp_path / "c")
    assert "baseline" not in resolve(m, reg)["evaluate-depth"].input_keys
