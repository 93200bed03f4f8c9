"""The flow's validity mask (flow params ``fb_check: true``): the forward-backward check and the view
on analytic flows, the stage's ``valid/`` against an independent DIS run, and its way to the batch."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import yaml

from jdof_pipe.derive import build_entry
from jdof_pipe.data.shard_entry import iter_part_frames
from jdof_pipe.flow.dis import DisFlow
from jdof_pipe.flow.validity import flow_validity
from jdof_pipe.manifest import load_manifest
from jdof_pipe.npzio import load_npz
from jdof_pipe.registry import Registry
from jdof_pipe.train.batch import collate, to_device
from jdof_pipe.train.ddp import DistEnv
from jdof_pipe.train.reader import make_stream
from stages.flow import STAGE as FLOW
from tests.toy_entries import PART, shard_entry

H, W = 40, 64
K = np.array([[40.0, 0.0, 32.0], [0.0, 40.0, 20.0], [0.0, 0.0, 1.0]])
REG = Registry({"flow": FLOW})


def test_validity_by_hand() -> None:
    """A 3 px shift right with its exact reverse: valid except the 3 columns that leave the view; a
    patch whose reverse flow does not point back: invalid there, and only there."""
    fwd = np.zeros((H, W, 2), np.float32)
    fwd[..., 0] = 3.0
    rev = -fwd
    valid = flow_validity(fwd, rev)
    assert valid.dtype == np.uint8
    expected = np.ones((H, W), np.uint8)
    expected[:, W - 3:] = 0                                          # x + 3 > W - 1
    np.testing.assert_array_equal(valid, expected)
    rev[10:20, 23:33] = (2.0, 0.0)                                   # what lands there (x 20..29) is off
    bad = flow_validity(fwd, rev)
    np.testing.assert_array_equal(bad[10:20, 20:30], 0)
    bad[10:20, 20:30] = 1
    np.testing.assert_array_equal(bad, expected)
    # UnFlow's tolerance: 0.01 of the squared lengths + 0.5 px^2; a 0.5 px mismatch passes
    rev[...] = -fwd + np.float32(0.5)
    np.testing.assert_array_equal(flow_validity(fwd, rev)[:, : W - 3], 1)


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("fbcheck")
    (folder / "m.yaml").write_text(yaml.safe_dump({"cache_root": "cache"}))
    manifest = load_manifest(folder / "m.yaml", REG)
    shards = shard_entry(manifest.cache_root, {"a": K, "b": K}, (W, H), textured=True)
    return manifest, shards


def test_the_stage_writes_the_mask_of_dis_forward_and_reverse(site) -> None:
    manifest, shards = site
    plain = build_entry(manifest, "flow", {"source": "dis"}, {"shards": shards}, registry=REG)
    entry = build_entry(manifest, "flow", {"source": "dis", "fb_check": True}, {"shards": shards}, registry=REG)
    assert entry.key != plain.key and entry.meta()["extra"] == {"fb_check": True}
    assert not plain.file(f"valid/{PART}.npz").exists()
    frames = {s["key"]: s for s in iter_part_frames(shards, PART)}
    dis = DisFlow()
    stored = load_npz(entry.file(f"valid/{PART}.npz"))
    assert sorted(stored) == ["a", "b"]
    for key, valid in stored.items():
        s = frames[key]
        np.testing.assert_array_equal(valid, flow_validity(dis(s["cur"], s["next"]), dis(s["next"], s["cur"])))
        assert 0.3 < valid.mean() < 1.0                              # the shifted texture's right edge leaves
    np.testing.assert_array_equal(load_npz(entry.file(f"flow/{PART}.npz"))["a"], load_npz(plain.file(f"flow/{PART}.npz"))["a"])


def test_the_mask_reaches_the_batch(site) -> None:
    manifest, shards = site
    entry = build_entry(manifest, "flow", {"source": "dis", "fb_check": True}, {"shards": shards}, registry=REG)
    env = DistEnv(0, 1, 0, torch.device("cpu"))
    samples = sorted(make_stream(shards, 0, 0, 2, env, flow=entry), key=lambda s: s["key"])
    stored = load_npz(entry.file(f"valid/{PART}.npz"))
    for s in samples:
        np.testing.assert_array_equal(s["flow_valid"].numpy(), stored[s["key"]])
    batch = to_device(collate(samples), torch.device("cpu"))
    assert batch.flow_valid is not None and batch.flow_valid.dtype == torch.bool
    assert batch.flow_valid.shape == (2, 1, H, W)
    assert torch.equal(batch.flow_valid[0, 0], torch.from_numpy(stored[samples[0]["key"]]) > 0)
    plain = build_entry(manifest, "flow", {"source": "dis"}, {"shards": shards}, registry=REG)
    assert to_device(collate(list(make_stream(shards, 0, 0, 2, env, flow=plain))), torch.device("cpu")).flow_valid is None
