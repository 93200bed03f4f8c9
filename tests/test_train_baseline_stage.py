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


def test_flow_automask_keys_train_only_when_set(tmp_path: Path) -> None:
    """Unset (the default) leaves train's key as it was before the switch existed; set, it changes
    it, and the baseline (whose loss has no L_flow) neither inherits it nor changes its key."""
    reg = Registry.from_entry_points()

    def nodes(**train: object) -> dict:
        folder = tmp_path / str(len(list(tmp_path.iterdir())))
        folder.mkdir()
        m = _manifest(folder, {"train": {"params": {"method": "paper", "epochs": 3, **train}},
                               "train-baseline": {}, "evaluate-depth": {}})
        return resolve(load_manifest(m, reg, cache_root=tmp_path / "c"), reg)

    plain, unset, on, other = nodes(), nodes(flow_automask=None), nodes(flow_automask=0.02), nodes(flow_automask=0.05)
    assert plain["train"].key == unset["train"].key
    assert len({plain["train"].key, on["train"].key, other["train"].key}) == 3
    assert "flow_automask" not in plain["train"].extra and on["train"].extra["flow_automask"] == 0.02
    assert on["train-baseline"].params["flow_automask"] is None
    assert on["train-baseline"].key == plain["train-baseline"].key


def test_the_paper_methods_region_and_refresh_params_leave_the_baseline_alone(tmp_path: Path) -> None:
    """monodepth2 has no regions: train's max_regions, dynamic_depth, depth_input and refresh params
    change train's key, not the baseline's (which keeps its own defaults)."""
    from stages.train import PARAMS as TRAIN_PARAMS
    from stages.train_baseline import PAPER_ONLY

    reg = Registry.from_entry_points()

    def nodes(**train: object) -> dict:
        folder = tmp_path / str(len(list(tmp_path.iterdir())))
        folder.mkdir()
        m = _manifest(folder, {"segment": {"params": {"mode": "paper"}},
                               "train": {"params": {"method": "paper", "epochs": 3, **train}},
                               "train-baseline": {}, "evaluate-depth": {}})
        return resolve(load_manifest(m, reg, cache_root=tmp_path / "c"), reg)

    paper = {"max_regions": 3, "dynamic_depth": True, "depth_input": "full", "refresh_every": 12,
             "refresh_mode": "rigid", "refresh_flow": "dis", "refresh_backward": True}
    assert sorted(paper) == sorted(PAPER_ONLY)
    plain, changed = nodes(), nodes(**paper)
    assert changed["train"].key != plain["train"].key
    assert changed["train-baseline"].key == plain["train-baseline"].key
    assert all(changed["train-baseline"].params[k] == TRAIN_PARAMS[k].default for k in paper)
    assert nodes(epochs=4)["train-baseline"].key != plain["train-baseline"].key  # the budget is still inherited


def test_the_refresh_segment_params_key_the_training(tmp_path: Path) -> None:
    """A refresh's masks are part of the training: the segment params a rigid refresh uses (rigid_px)
    change train's key, not the cold-start masks' (paper mode does not key them) nor the baseline's;
    without a refresh they change nothing."""
    reg = Registry.from_entry_points()

    def nodes(segment: dict, **train: object) -> dict:
        folder = tmp_path / str(len(list(tmp_path.iterdir())))
        folder.mkdir()
        m = _manifest(folder, {"segment": {"params": {"mode": "paper", **segment}},
                               "train": {"params": {"method": "paper", "epochs": 3, **train}},
                               "train-baseline": {}, "evaluate-depth": {}})
        return resolve(load_manifest(m, reg, cache_root=tmp_path / "c"), reg)

    rigid = {"refresh_every": 2, "refresh_mode": "rigid", "refresh_flow": "dis"}
    a, b = nodes({"rigid_px": 20.0}, **rigid), nodes({"rigid_px": 26.4}, **rigid)
    assert a["segment"].key == b["segment"].key
    assert a["train"].key != b["train"].key and a["train"].extra["refresh_segment"] != b["train"].extra["refresh_segment"]
    assert a["train-baseline"].key == b["train-baseline"].key and "refresh_segment" not in a["train-baseline"].extra
    never_a, never_b = nodes({"rigid_px": 20.0}, refresh_every=0), nodes({"rigid_px": 26.4}, refresh_every=0)
    assert never_a["train"].key == never_b["train"].key and "refresh_segment" not in never_a["train"].extra
