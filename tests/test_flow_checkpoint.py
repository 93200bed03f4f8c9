"""CheckpointFlow: known outputs from hand-set weights, scale -> full-resolution pixels, batching,
and the errors a user can cause (another architecture, a corrupt file, bad frames, bad device)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from jdof_pipe.checkpoint import save_checkpoint, save_flownet
from jdof_pipe.errors import UserError
from jdof_pipe.flow.checkpoint import CheckpointFlow
from jdof_pipe.models import FlowNet, ModelConfig, UNetConfig

WIDTHS = (4, 8, 16, 32)
CONFIG = ModelConfig(flow=UNetConfig(WIDTHS), num_scales=3)


def _constant_net(biases: list[tuple[float, float]]) -> FlowNet:
    """Every parameter zero except the heads' biases: scale s outputs ``biases[s]`` everywhere (the
    heads predict flow / ``FlowNet.OUTPUT_SCALE``)."""
    net = FlowNet(WIDTHS, len(biases))
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
        for head, b in zip(net.heads, biases):
            head.bias.copy_(torch.tensor(b) / FlowNet.OUTPUT_SCALE)
    return net


def _frames(rng: np.random.Generator, n: int, h: int, w: int) -> list[dict]:
    return [{"key": f"s{i}", "cur": rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
             "next": rng.integers(0, 256, (h, w, 3), dtype=np.uint8)} for i in range(n)]


def test_constant_flow_and_scale_to_full_resolution(tmp_path: Path) -> None:
    path = tmp_path / "const.pt"
    save_flownet(path, _constant_net([(1.5, -0.25), (1.25, -0.5), (0.75, 2.0)]), CONFIG)
    s = _frames(np.random.default_rng(0), 1, 50, 90)[0]
    fine = CheckpointFlow(path, "cpu")(s["cur"], s["next"])
    assert fine.shape == (50, 90, 2) and fine.dtype == np.float32
    np.testing.assert_allclose(fine, np.broadcast_to([1.5, -0.25], (50, 90, 2)), rtol=0, atol=1e-6)
    # scale 1 runs at 45x25 (50x90 halved): vectors x 90/45 and 50/25
    half = CheckpointFlow(path, "cpu", scale=1)(s["cur"], s["next"])
    np.testing.assert_allclose(half, np.broadcast_to([2.5, -1.0], (50, 90, 2)), rtol=0, atol=1e-6)
    # scale 2: 50 -> 25 -> 12 rows, 90 -> 45 -> 22 columns (max-pool floors): x 90/22 and 50/12
    coarse = CheckpointFlow(path, "cpu", scale=2)(s["cur"], s["next"])
    np.testing.assert_allclose(coarse, np.broadcast_to([0.75 * 90 / 22, 2.0 * 50 / 12], (50, 90, 2)), atol=1e-5)
    with pytest.raises(UserError, match="scale 3"):
        CheckpointFlow(path, "cpu", scale=3)


def test_batches_equal_single_samples_and_keep_keys(tmp_path: Path) -> None:
    torch.manual_seed(3)
    net = FlowNet(WIDTHS, 3)
    with torch.no_grad():
        for head in net.heads:
            head.weight.mul_(50.0)  # a non-trivial flow field
            head.bias.uniform_(-1.0, 1.0).div_(FlowNet.OUTPUT_SCALE)  # flows of about +-1 px
    path = tmp_path / "random.pt"
    save_flownet(path, net, CONFIG)
    flow = CheckpointFlow(path, "cpu")
    rng = np.random.default_rng(1)
    samples = _frames(rng, 5, 32, 48)
    other = _frames(rng, 1, 48, 64)[0] | {"key": "big"}
    stream = samples[:3] + [other] + samples[3:]  # a size change in the middle flushes the batch
    out = flow.flow_many(iter(stream), batch_size=2)
    assert list(out) == ["s0", "s1", "s2", "big", "s3", "s4"]
    assert out["big"].shape == (48, 64, 2) and out["s0"].shape == (32, 48, 2)
    for s in stream:
        single = flow(s["cur"], s["next"])
        np.testing.assert_allclose(out[s["key"]], single, rtol=1e-5, atol=1e-5)  # float32 batch vs single
    assert float(np.abs(out["s0"]).mean()) > 0.05
    assert not np.allclose(out["s0"], out["s1"])
    assert float(np.abs(out["s0"] - out["s0"].mean(axis=(0, 1))).max()) > 1e-3  # not a constant field


def test_auto_device_and_bad_device(tmp_path: Path) -> None:
    path = tmp_path / "c.pt"
    save_flownet(path, _constant_net([(0.0, 0.0)] * 3), CONFIG)
    assert CheckpointFlow(path).device.type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(UserError, match="device"):
        CheckpointFlow(path, "tpu")
    if not torch.cuda.is_available():
        with pytest.raises(UserError, match="CUDA is not available"):
            CheckpointFlow(path, "cuda")


def test_other_architecture_and_corrupt_files_name_the_file(tmp_path: Path) -> None:
    other = tmp_path / "other.pt"
    save_flownet(other, FlowNet((2, 4, 8, 16), 3), CONFIG)  # config says widths 4, 8, 16, 32
    with pytest.raises(UserError, match=r"other\.pt.*another architecture"):
        CheckpointFlow(other, "cpu")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(UserError, match=r"corrupt\.pt"):
        CheckpointFlow(corrupt, "cpu")
    truncated = tmp_path / "truncated.pt"
    save_flownet(truncated, FlowNet(WIDTHS, 3), CONFIG)
    truncated.write_bytes(truncated.read_bytes()[:1000])
    with pytest.raises(UserError, match=r"truncated\.pt"):
        CheckpointFlow(truncated, "cpu")
    depth = tmp_path / "depth.pt"
    save_checkpoint(depth, "depthnet", {"state_dict": {}})
    with pytest.raises(UserError, match=r"depth\.pt.*no FlowNet"):
        CheckpointFlow(depth, "cpu")
    with pytest.raises(UserError, match=r"missing\.pt"):
        CheckpointFlow(tmp_path / "missing.pt", "cpu")


def test_bad_frames_name_the_sample(tmp_path: Path) -> None:
    path = tmp_path / "c.pt"
    save_flownet(path, _constant_net([(0.0, 0.0)] * 3), CONFIG)
    flow = CheckpointFlow(path, "cpu")
    good = _frames(np.random.default_rng(0), 1, 32, 32)[0]
    bad = [dict(good, key="gray", cur=good["cur"][..., 0]),
           dict(good, key="float", next=good["next"].astype(np.float32)),
           dict(good, key="sizes", next=good["next"][:16]),
           dict(good, key="tiny", cur=good["cur"][:8], next=good["next"][:8])]
    for s in bad:
        with pytest.raises(UserError, match=f"sample '{s['key']}'"):
            flow.flow_many([s])
    with pytest.raises(UserError, match="duplicate"):
        flow.flow_many([good, good])
