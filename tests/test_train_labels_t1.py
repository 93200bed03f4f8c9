"""Frame t+1's labels on their way to the loss: segment entry -> reader -> Batch -> build_region_batch."""

from __future__ import annotations


import numpy as np
import pytest
import torch

from jdof_pipe.cache.entry import Entry
from jdof_pipe.losses import JointLossConfig
from jdof_pipe.npzio import load_npz, save_npz
from jdof_pipe.stage import PartWriter
from jdof_pipe.train import step
from jdof_pipe.train.batch import collate, to_device
from jdof_pipe.train.ddp import DistEnv
from jdof_pipe.train.nets import plain
from jdof_pipe.segmentation.layout import has_labels_t1
from jdof_pipe.train.reader import make_stream
from tests.eval_world import tiny_nets
from tests.toy_entries import PART, flow_entry, make_entry, run_segment, shard_entry

H, W = 32, 64
K = np.array([[40.0, 0.0, 32.0], [0.0, 40.0, 16.0], [0.0, 0.0, 1.0]])
KEYS = ("a", "b", "c")


def square_flow(i: int) -> np.ndarray:
    """A 12 x 12 square moving (3 + i, 1) px over a still background."""
    flow = np.zeros((H, W, 2), np.float32)
    flow[8:20, 10 + 4 * i:22 + 4 * i] = (3.0 + i, 1.0)
    return flow


@pytest.fixture(scope="module")
def entries(tmp_path_factory: pytest.TempPathFactory) -> tuple[Entry, Entry]:
    folder = tmp_path_factory.mktemp("labels-t1")
    shards = shard_entry(folder / "cache", {k: K for k in KEYS}, (W, H))
    flow = flow_entry(folder / "cache", shards, {PART: {k: square_flow(i) for i, k in enumerate(KEYS)}})
    return shards, run_segment(folder, flow, mode="paper", min_area=0)


def _batch(shards: Entry, segment: Entry):
    env = DistEnv(0, 1, 0, torch.device("cpu"))
    samples = sorted(make_stream(shards, 0, 0, 3, env, segment), key=lambda s: s["key"])
    return samples, to_device(collate(samples), torch.device("cpu"))


def test_labels_t1_reach_the_batch(entries) -> None:
    shards, segment = entries
    assert has_labels_t1(segment)
    samples, batch = _batch(shards, segment)
    stored, labels = (load_npz(segment.file(f"{d}/{PART}.npz")) for d in ("labels_t1", "labels"))
    for i, s in enumerate(samples):
        np.testing.assert_array_equal(s["labels_t1"].numpy(), stored[s["key"]])
        # the square's region (the square less the corners the segmentation rounds off), moved by
        # the square's integer flow (3 + i, 1)
        square = np.zeros((H, W), bool)
        square[8:20, 10 + 4 * i:22 + 4 * i] = True
        region = labels[s["key"]] == 1
        assert (region <= square).all() and region.sum() >= square.sum() - 4
        expected = np.zeros((H, W), np.uint8)
        expected[1:, 3 + i:] = region[:-1, :-(3 + i)]
        np.testing.assert_array_equal(stored[s["key"]], expected)
    assert batch.labels_t1 is not None and batch.labels_t1.dtype == torch.long
    assert batch.labels_t1.shape == (3, H, W) and not torch.equal(batch.labels_t1, batch.labels)


def old_layout(segment: Entry) -> Entry:
    """The same labels in an entry without ``labels_t1`` (a segment entry from before stage v3)."""
    labels = load_npz(segment.file(f"labels/{PART}.npz"))

    def write(pw: PartWriter) -> None:
        save_npz(pw.path(f"labels/{PART}.npz"), labels)

    return make_entry(segment.root, "segment", "oldlayout", {}, {}, {PART: write})


def test_an_entry_without_labels_t1_reuses_frame_t_masks(entries, monkeypatch: pytest.MonkeyPatch) -> None:
    shards, segment = entries
    seen: dict[str, object] = {}
    real = step.build_region_batch

    def spy(frames_t, frames_t1, masks_t, masks_t1=None, **kw):
        seen["masks_t"], seen["masks_t1"] = masks_t, masks_t1
        return real(frames_t, frames_t1, masks_t, masks_t1, **kw)

    monkeypatch.setattr(step, "build_region_batch", spy)
    nets = plain(tiny_nets(0))
    cfg = JointLossConfig()

    _, batch = _batch(shards, segment)
    obj, n = step.paper_objectives(nets, batch, cfg)
    assert torch.isfinite(obj.depth_pose) and n == 6  # 3 samples x (static + square)
    masks_t1 = seen["masks_t1"]
    assert isinstance(masks_t1, torch.Tensor) and masks_t1.shape == seen["masks_t"].shape  # same R
    np.testing.assert_array_equal(masks_t1[:, 1].numpy(), (batch.labels_t1 == 1).numpy())

    old = old_layout(segment)
    assert not has_labels_t1(old)
    samples, batch = _batch(shards, old)
    assert "labels_t1" not in samples[0] and batch.labels_t1 is None
    obj, n = step.paper_objectives(nets, batch, cfg)
    assert torch.isfinite(obj.depth_pose) and n == 6 and seen["masks_t1"] is None  # masks_t reused


def test_capped_regions_cap_frame_t1_too(entries, monkeypatch: pytest.MonkeyPatch) -> None:
    shards, segment = entries
    _, batch = _batch(shards, segment)
    seen: dict[str, torch.Tensor] = {}
    monkeypatch.setattr(step, "build_region_batch", lambda ft, ft1, mt, mt1=None: seen.update(t=mt, t1=mt1) or 1 / 0)
    with pytest.raises(ZeroDivisionError):
        step.paper_objectives(plain(tiny_nets(0)), batch, JointLossConfig(), max_regions=0)
    assert seen["t"].shape[1] == seen["t1"].shape[1] == 1 and seen["t1"].sum() == H * W * 3  # all primary
