"""Networks: output shapes and ranges, torchvision parameter names, ImageNet loading, configs,
the paper preset's parameter count and the batched joint forward."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from jdof_pipe.errors import UserError
from jdof_pipe.models import (DepthNet, FlowNet, JointNets, ModelConfig, PoseNet, count_parameters,
                              disp_to_depth, joint_forward, load_imagenet_vgg16)



# torchvision vgg16 (cfg "D"): conv layers sit at these indices of ``features``
TV_CONV_INDICES = [0, 2, 5, 7, 10, 12, 14, 17, 19, 21, 24, 26, 28]
TV_CONV_SHAPES = [(64, 3), (64, 64), (128, 64), (128, 128), (256, 128), (256, 256), (256, 256),
                  (512, 256), (512, 512), (512, 512), (512, 512), (512, 512), (512, 512)]


def fake_torchvision_vgg16() -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    sd: dict[str, torch.Tensor] = {}
    for i, (co, ci) in zip(TV_CONV_INDICES, TV_CONV_SHAPES):
        sd[f"features.{i}.weight"] = torch.randn(co, ci, 3, 3, generator=g) * 0.01
        sd[f"features.{i}.bias"] = torch.randn(co, generator=g)
    for i in (0, 3, 6):  # classifier entries exist in the real file; small stand-ins, ignored
        sd[f"classifier.{i}.weight"] = torch.zeros(2, 2)
        sd[f"classifier.{i}.bias"] = torch.zeros(2)
    return sd


def test_depthnet_outputs_four_sigmoid_scales() -> None:
    net = DepthNet([2, 3, 4, 4, 4], num_scales=4)
    out = net(torch.rand(2, 3, 32, 48))
    assert [tuple(d.shape) for d in out] == [(2, 1, 32, 48), (2, 1, 16, 24), (2, 1, 8, 12), (2, 1, 4, 6)]
    assert all(((d > 0) & (d < 1)).all() for d in out)


def test_unet_handles_sizes_not_divisible_by_16() -> None:
    out = DepthNet([2, 3, 4, 4, 4])(torch.rand(1, 3, 36, 50))
    assert tuple(out[0].shape) == (1, 1, 36, 50) and tuple(out[3].shape) == (1, 1, 4, 6)


def test_flownet_outputs_and_small_initial_flow() -> None:
    torch.manual_seed(0)
    net = FlowNet([2, 3, 4, 4, 4], num_scales=4)
    with torch.no_grad():
        out = net(torch.rand(2, 6, 32, 64))
    assert [tuple(f.shape) for f in out] == [(2, 2, 32, 64), (2, 2, 16, 32), (2, 2, 8, 16), (2, 2, 4, 8)]
    # the heads start near zero (init / OUTPUT_SCALE): well under a pixel, but not dead
    assert all(0.0 < float(f.abs().max()) < 1.0 for f in out)
    with torch.no_grad():
        for head in net.heads:
            head.weight.mul_(FlowNet.OUTPUT_SCALE / 0.1)  # a unit-initialised head
        unit = net(torch.rand(2, 6, 32, 64))
    assert float(unit[0].abs().max()) > 10 * float(out[0].abs().max())


def test_disp_to_depth_monodepth2_values() -> None:
    disp = torch.tensor([0.0, 1.0, 0.5])
    scaled, depth = disp_to_depth(disp, 0.1, 100.0)
    assert torch.allclose(depth[:2], torch.tensor([100.0, 0.1]))
    assert torch.allclose(scaled[2], torch.tensor(0.01 + 0.5 * (10.0 - 0.01)))
    assert torch.allclose(depth * scaled, torch.ones(3))


def test_posenet_has_torchvision_vgg16_names() -> None:
    with torch.device("meta"):
        net = PoseNet()
    sd = net.encoder.state_dict()
    expect = {f"features.{i}.{p}" for i in TV_CONV_INDICES for p in ("weight", "bias")}
    assert set(sd) == expect
    for i, (co, ci) in zip(TV_CONV_INDICES, TV_CONV_SHAPES):
        assert tuple(sd[f"features.{i}.weight"].shape) == (co, 2 * ci if i == 0 else ci, 3, 3)
    # VGG-16's conv features have 14,714,688 parameters with 3 input channels
    assert count_parameters(net.encoder) == 14_714_688 + 64 * 3 * 9


def test_load_imagenet_vgg16_splits_first_conv(tmp_path: Path) -> None:
    sd = fake_torchvision_vgg16()
    path = tmp_path / "vgg16-397923af.pth"
    torch.save(sd, path)
    net = PoseNet()
    assert load_imagenet_vgg16(net, path) == 26
    w0 = net.encoder.features[0].weight.detach()
    assert torch.equal(w0[:, :3], sd["features.0.weight"] / 2) and torch.equal(w0[:, 3:], w0[:, :3])
    assert torch.equal(net.encoder.features[28].weight.detach(), sd["features.28.weight"])
    # two equal frames give the 3-channel ImageNet conv's response
    x = torch.rand(1, 3, 8, 8)
    ref = torch.nn.functional.conv2d(x, sd["features.0.weight"], sd["features.0.bias"], padding=1)
    assert torch.allclose(net.encoder.features[0](torch.cat((x, x), 1)), ref, atol=1e-5)


@pytest.mark.parametrize("break_it", ["shape", "missing", "bn", "garbage", "absent"])
def test_load_imagenet_vgg16_rejects_mismatch(tmp_path: Path, break_it: str) -> None:
    sd = fake_torchvision_vgg16()
    path = tmp_path / "vgg16-bad.pth"
    if break_it == "shape":
        sd["features.2.weight"] = torch.zeros(64, 32, 3, 3)
    elif break_it == "missing":
        del sd["features.26.bias"]
    elif break_it == "bn":  # vgg16_bn: different indices
        sd["features.1.weight"] = torch.ones(64)
    if break_it == "garbage":
        path.write_bytes(b"not a checkpoint")
    elif break_it != "absent":
        torch.save(sd, path)
    with torch.device("meta"):
        net = PoseNet()
    with pytest.raises(UserError, match="vgg16-bad.pth"):
        load_imagenet_vgg16(net, path)


def test_demo_widths_reject_imagenet(tmp_path: Path) -> None:
    path = tmp_path / "vgg16.pth"
    torch.save(fake_torchvision_vgg16(), path)
    net = JointNets(ModelConfig.from_dict("demo")).pose
    with pytest.raises(UserError, match="vgg16.pth"):
        load_imagenet_vgg16(net, path)


def test_paper_preset_parameter_count() -> None:
    with torch.device("meta"):
        nets = JointNets(ModelConfig.from_dict("paper"))
    counts = {k: count_parameters(getattr(nets, k)) for k in ("depth", "flow", "pose")}
    total = sum(counts.values())
    print(f"paper preset parameters: {counts}, total {total / 1e6:.2f} M (paper: 93.2 M)")
    assert abs(total - 93.2e6) / 93.2e6 < 0.05


def test_config_from_dict_overrides_and_errors() -> None:
    cfg = ModelConfig.from_dict({"preset": "demo", "depth": {"widths": [8, 8, 8, 8, 8, 8]}, "max_depth": 80})
    assert cfg.depth.widths == (8,) * 6 and cfg.max_depth == 80.0
    assert cfg.flow == ModelConfig.from_dict("demo").flow
    assert ModelConfig.from_dict(None) == ModelConfig.from_dict("paper")
    for bad, key in [({"colour": 1}, "models.colour"), ({"depth": {"widths": [4, 4]}}, "models.depth.widths"),
                     ({"pose": {"widths": [1, 2, 3]}}, "models.pose.widths"),
                     ({"preset": "huge"}, "models.preset"), ({"depth": {"width": 3}}, "models.depth.width"),
                     ({"num_scales": 0}, "models.num_scales")]:
        with pytest.raises(UserError, match=key.replace(".", r"\.")):
            ModelConfig.from_dict(bad)


def test_joint_forward_one_call_per_net_and_pair_order(tiny_nets: dict) -> None:
    torch.manual_seed(0)
    nets = JointNets(ModelConfig.from_dict(tiny_nets))
    calls = {"depth": 0, "pose": 0, "flow": 0}
    for name in calls:
        getattr(nets, name).register_forward_hook(lambda *_, n=name: calls.__setitem__(n, calls[n] + 1))
    b, n = 2, 5
    ft, ft1 = torch.rand(b, 3, 32, 64), torch.rand(b, 3, 32, 64)
    rt, rt1 = torch.rand(n, 3, 32, 64), torch.rand(n, 3, 32, 64)
    out = joint_forward(nets, ft, ft1, rt, rt1)
    assert calls == {"depth": 1, "pose": 1, "flow": 1}
    assert len(out.disp_t) == 4 and out.disp_t[0].shape == (n, 1, 32, 64) and out.disp_t1[3].shape == (n, 1, 4, 8)
    assert out.pose_fwd.shape == (n, 6) and out.flows[0].shape == (b, 2, 32, 64)
    with torch.no_grad():
        assert torch.allclose(out.pose_fwd, nets.pose(torch.cat((rt, rt1), 1)), atol=1e-6)
        assert torch.allclose(out.pose_bwd, nets.pose(torch.cat((rt1, rt), 1)), atol=1e-6)
        assert torch.allclose(out.disp_t1[0], nets.depth(rt1)[0], atol=1e-6)


@pytest.mark.parametrize("net", ["depth", "flow"])
def test_unet_features_keep_their_scale_at_init(net: str) -> None:
    """He init: the bottleneck of the demo U-Net carries the signal (with PyTorch's default init
    its std fell to 0.045x the first layer's and the initial disparity was constant to 1 %)."""
    torch.manual_seed(0)
    nets = JointNets(ModelConfig.from_dict("demo"))
    module = getattr(nets, net)
    stds: dict[str, float] = {}
    for name, m in module.unet.named_modules():
        if name in ("down.0", f"down.{len(module.unet.widths) - 1}"):
            m.register_forward_hook(lambda m, i, o, name=name: stds.__setitem__(name, float(o.detach().std())))
    x = torch.rand(2, 3 if net == "depth" else 6, 64, 208)
    out = module(x)
    deepest = f"down.{len(module.unet.widths) - 1}"
    assert stds[deepest] > 0.3 * stds["down.0"], stds
    if net == "depth":
        assert float(out[0].detach().std()) > 0.02  # the initial disparity varies across the image


def test_posenet_encoder_keeps_its_scale_at_init() -> None:
    torch.manual_seed(0)
    pose = JointNets(ModelConfig.from_dict("demo")).pose
    feats = pose.encoder((torch.rand(2, 6, 64, 208) - pose.mean) / pose.std)
    assert float(feats.std()) > 0.1
