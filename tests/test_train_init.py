"""``init_checkpoint`` on the ``train`` stage: a fresh run starts from another train checkpoint's
network weights (not its optimisers or counters); the key hashes the file's bytes, not its path;
a missing, corrupt, wrong-kind or mis-shaped file is exit 2 with one line naming it.
``flownet_init: pretrain``: only the FlowNet starts from the ``flow-pretrain`` stage's checkpoint
(here distilled from the ``flow`` stage's DIS flow through the runner)."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest
import torch
import yaml
from click.testing import CliRunner

import stages.flow_pretrain
from jdof_pipe.cache.keys import cache_key
from jdof_pipe.checkpoint import load_checkpoint, load_flownet, save_checkpoint
from jdof_pipe.cli.main import cli
from jdof_pipe.errors import UserError
from jdof_pipe.flow.objectives import metrics
from jdof_pipe.manifest import load_manifest
from jdof_pipe.models import JointNets, ModelConfig
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.train.init_weights import load_init_weights
from jdof_pipe.train.rng import seed_all
from tests.helpers import REG, UPSTREAM
from tests.helpers import STAGE_NETS as TINY

# the monodepth2 baseline needs no masks: synth -> shard is the whole upstream
BASE = {"method": "monodepth2", "epochs": 1, "max_steps_per_epoch": 1, "batch_size": 2, "num_workers": 0,
        "device": "cpu", "models": TINY}


def write_manifest(folder: Path, name: str, **train: object) -> Path:
    path = folder / f"{name}.yaml"
    body = {"cache_root": "cache", "seed": 3, "datasets": {"synthetic": {"format": "synth"}},
            "stages": {"synth": UPSTREAM["synth"], "shard": UPSTREAM["shard"],
                       "train": {"params": {**BASE, **train}}}}
    path.write_text(yaml.safe_dump(body))
    return path


def train_node(m: Path):
    return resolve(load_manifest(m, REG), REG, ["train"])["train"]


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder whose cache holds synth, shard and a one-step train entry; returns its checkpoint.pt."""
    folder = tmp_path_factory.mktemp("init-world")
    m = write_manifest(folder, "source")
    run(load_manifest(m, REG), REG, ["train"], workers=1, echo=lambda _: None)
    return train_node(m).entry.file("checkpoint.pt")


def test_a_fresh_run_starts_from_the_files_weights_not_its_optimisers(source: Path) -> None:
    folder = source.parents[3]
    m = write_manifest(folder, "init", epochs=0, init_checkpoint=str(source))
    run(load_manifest(m, REG), REG, ["train"], workers=1, echo=lambda _: None)
    node = train_node(m)
    got = load_checkpoint(node.entry.file("checkpoint.pt"), kind="train")
    src = load_checkpoint(source, kind="train")
    assert src["state"]["step"] == 1 and src["optimizers"]["depth"]["state"]  # trained one step
    seed_all(3)
    fresh = JointNets(ModelConfig.from_dict(TINY))  # what the run would start from without the file
    moved = 0.0
    for net in ("depth", "pose", "flow"):
        for k, v in src["models"][net].items():
            assert torch.equal(got["models"][net][k], v), (net, k)
            moved = max(moved, float((v.float() - getattr(fresh, net).state_dict()[k].float()).abs().max()))
        assert got["optimizers"][net]["state"] == {}  # fresh Adam state
        assert got["schedulers"][net]["last_epoch"] == 0
    assert moved > 0  # the file's weights are not the seed's initial ones
    assert got["state"]["step"] == 0 and got["state"]["epoch"] == 0
    assert node.entry.meta()["extra"]["init_checkpoint_sha256"] == node.extra["init_checkpoint_sha256"]


def test_the_key_hashes_the_files_bytes_not_its_path(source: Path, tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    folder = source.parents[3]
    m = write_manifest(folder, "plain")
    plain, seed = train_node(m), load_manifest(m, REG).seed
    params = {k: v for k, v in plain.params.items() if k != "init_checkpoint"}
    before = cache_key("train", plain.stage.version, plain.stage.keyed_params(params), plain.input_keys,
                       {"seed": seed})
    assert plain.extra == {"seed": seed} and plain.key == before  # unset: nothing but the seed in extra
    base = train_node(write_manifest(folder, "a", init_checkpoint=str(source))).key
    copy = tmp_path / "moved" / "pretrained.pt"
    copy.parent.mkdir()
    shutil.copyfile(source, copy)
    monkeypatch.setenv("PRETRAINED", str(copy.parent))
    assert train_node(write_manifest(tmp_path, "b", init_checkpoint="moved/pretrained.pt")).key == base
    assert train_node(write_manifest(tmp_path, "c", init_checkpoint="${PRETRAINED}/pretrained.pt")).key == base
    data = bytearray(copy.read_bytes())
    data[len(data) // 2] ^= 0x01
    copy.write_bytes(bytes(data))
    changed = train_node(write_manifest(tmp_path, "d", init_checkpoint=str(copy))).key
    assert len({plain.key, base, changed}) == 3


def _other_widths(path: Path) -> Path:
    other = dict(TINY, depth={"widths": [4, 8, 8, 8, 16]})
    seed_all(0)
    nets = JointNets(ModelConfig.from_dict(other))
    save_checkpoint(path, "train", {"models": {n: getattr(nets, n).state_dict() for n in ("depth", "pose", "flow")}})
    return path


def _corrupt(source: Path, path: Path) -> Path:
    data = bytearray(source.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    return path


@pytest.mark.parametrize("bad, expect", [
    (lambda src, d: d / "nope.pt", "init_checkpoint not found: {p}"),
    (lambda src, d: _corrupt(src, d / "flipped.pt"), "{p}: "),
    (lambda src, d: src.with_name("flownet.pt"), "{p}: a 'flownet' checkpoint, expected 'train'"),
    (lambda src, d: _other_widths(d / "wider.pt"), "{p}: init_checkpoint depth weights do not fit"),
], ids=["missing", "corrupt", "wrong-kind", "mis-shaped"])
def test_a_bad_file_is_exit_2_with_one_line_naming_it(source: Path, tmp_path: Path, bad, expect: str) -> None:
    p = bad(source, tmp_path)
    m = write_manifest(source.parents[3], f"bad-{tmp_path.name}", init_checkpoint=str(p))
    res = CliRunner().invoke(cli, ["run", "train", "-m", str(m)])
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1, (res.exit_code, res.output)
    assert lines[0].startswith("error: ") and expect.format(p=p) in lines[0], lines[0]
    assert "Traceback" not in res.output
    if p.is_file():  # the same check in-process names the file too
        with pytest.raises(UserError, match=str(p)):
            load_init_weights(JointNets(ModelConfig.from_dict(TINY)), p)


# -- flownet_init: pretrain: the FlowNet starts from the flow-pretrain stage (distilled from DIS) -------

PRE_REG = Registry({**{n: REG.get(n) for n in REG.names()}, "flow-pretrain": stages.flow_pretrain.STAGE})
PRETRAIN = {"objective": "distill", "models": TINY, "epochs": 1, "max_steps": 2, "batch_size": 2, "device": "cpu"}


def write_pretrain_manifest(folder: Path, name: str, pretrain: dict | None = None, **train: object) -> Path:
    path = folder / f"{name}.yaml"
    body = yaml.safe_load(write_manifest(folder, name, **train).read_text())
    body["stages"].update(flow=UPSTREAM["flow"], **{"flow-pretrain": {"params": {**PRETRAIN, **(pretrain or {})}}})
    path.write_text(yaml.safe_dump(body))
    return path


def test_flownet_init_pretrain_starts_the_flownet_from_the_distilled_checkpoint(source: Path) -> None:
    folder = source.parents[3]
    m = write_pretrain_manifest(folder, "pre", epochs=0, flownet_init="pretrain")
    run(load_manifest(m, PRE_REG), PRE_REG, ["train"], workers=1, echo=lambda _: None)
    nodes = resolve(load_manifest(m, PRE_REG), PRE_REG, ["train"])
    pre, node = nodes["flow-pretrain"], nodes["train"]
    assert node.input_keys["flownet"] == pre.key and pre.input_keys["flow"] == nodes["flow"].key
    summary = json.loads(pre.entry.file("summary.json").read_text())
    assert (summary["objective"], summary["flow_key"], summary["steps"]) == ("distill", nodes["flow"].key, 2)
    with open(pre.entry.file("metrics.csv"), newline="") as f:
        assert next(csv.reader(f)) == list(metrics("distill"))
    got = load_checkpoint(node.entry.file("checkpoint.pt"), kind="train")["models"]
    distilled = load_flownet(pre.entry.file("flownet.pt")).state_dict()
    seed_all(3)
    fresh = JointNets(ModelConfig.from_dict(TINY))
    for k, v in distilled.items():
        assert torch.equal(got["flow"][k], v), k
    assert any(not torch.equal(v, fresh.flow.state_dict()[k]) for k, v in distilled.items())
    for net in ("depth", "pose"):  # only the FlowNet comes from the file
        for k, v in getattr(fresh, net).state_dict().items():
            assert torch.equal(got[net][k], v), (net, k)
    assert node.key != train_node(write_manifest(folder, "pre-off", epochs=0)).key


def test_flownet_init_errors_are_one_line(source: Path) -> None:
    folder = source.parents[3]
    with pytest.raises(UserError, match="flownet_init: pretrain and init_checkpoint"):
        load_manifest(write_pretrain_manifest(folder, "both", flownet_init="pretrain",
                                              init_checkpoint=str(source)), PRE_REG)
    wide = dict(TINY, flow={"widths": [4, 8, 8, 8, 16]})
    m = write_pretrain_manifest(folder, "wide", {"models": wide}, epochs=0, flownet_init="pretrain")
    with pytest.raises(UserError, match="flownet.pt: flownet_init: pretrain: the flow-pretrain FlowNet does not fit"):
        run(load_manifest(m, PRE_REG), PRE_REG, ["train"], workers=1, echo=lambda _: None)
