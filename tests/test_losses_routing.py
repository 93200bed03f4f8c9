"""Gradient routing of the joint objective, and its values on an analytic fronto-parallel scene."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from jdof_pipe.losses import JointLossConfig, build_region_batch, joint_objectives, masks_from_labels
from jdof_pipe.models import JointNets, JointOutputs, ModelConfig, joint_forward
from tests.helpers import TINY_NETS


TINY = TINY_NETS
H, W = 32, 64


def batch():
    g = torch.Generator().manual_seed(0)
    frames_t = torch.rand(2, 3, H, W, generator=g)
    frames_t1 = torch.roll(frames_t, shifts=1, dims=3)
    labels = torch.zeros(2, H, W, dtype=torch.long)
    labels[0, 8:20, 10:30] = 1
    labels[0, 20:, 40:] = 2
    K = torch.tensor([[0.58 * W, 0, W / 2], [0, 1.92 * H, H / 2], [0, 0, 1]]).expand(2, 3, 3)
    return frames_t, frames_t1, labels, K


def grads(obj: torch.Tensor, module: torch.nn.Module) -> list[torch.Tensor | None]:
    params = list(module.parameters())
    return list(torch.autograd.grad(obj, params, retain_graph=True, allow_unused=True))


def nonzero(gs: list[torch.Tensor | None]) -> bool:
    return any(g is not None and g.abs().sum() > 0 for g in gs)


def test_each_network_gets_only_its_objective() -> None:
    torch.manual_seed(0)
    nets = JointNets(ModelConfig.from_dict(TINY))
    frames_t, frames_t1, labels, K = batch()
    rb = build_region_batch(frames_t, frames_t1, masks_from_labels(labels))
    assert rb.images_t.shape[0] == 4  # sample 0 has 3 regions, sample 1 only the primary
    out = joint_forward(nets, frames_t, frames_t1, rb.images_t, rb.images_t1)
    obj = joint_objectives(out, frames_t, frames_t1, K, rb)

    assert not nonzero(grads(obj.depth_pose, nets.flow))
    assert nonzero(grads(obj.depth_pose, nets.depth)) and nonzero(grads(obj.depth_pose, nets.pose))
    assert not nonzero(grads(obj.flow, nets.depth)) and not nonzero(grads(obj.flow, nets.pose))
    assert nonzero(grads(obj.flow, nets.flow))
    # the flow term really reaches DepthNet and PoseNet (with the FlowNet output as a constant)
    flow_dp = obj.depth_pose - torch.as_tensor(obj.terms["ph"])
    assert abs(flow_dp.item() - 0.1 * obj.terms["flow_dp"]) < 1e-5
    no_flow = joint_objectives(out, frames_t, frames_t1, K, rb, JointLossConfig(flow_weight=0.0))
    g_with, g_without = grads(obj.depth_pose, nets.depth), grads(no_flow.depth_pose, nets.depth)
    assert any(not torch.allclose(a, b) for a, b in zip(g_with, g_without) if a is not None)
    # one backward of the sum gives every net exactly its own objective's gradient
    expect = {name: grads(obj.flow if name == "flow" else obj.depth_pose, getattr(nets, name))
              for name in ("depth", "pose", "flow")}
    (obj.depth_pose + obj.flow).backward()
    for name, gs in expect.items():
        for p, g in zip(getattr(nets, name).parameters(), gs):
            assert torch.allclose(p.grad, torch.zeros_like(p.grad) if g is None else g, atol=1e-7)


def texture(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    return np.stack([0.5 + 0.2 * np.sin(1.3 * X) * np.cos(1.1 * Y), 0.5 + 0.2 * np.cos(0.9 * X - 1.4 * Y),
                     0.5 + 0.2 * np.sin(0.7 * X + 0.8 * Y)])


def test_objective_values_on_analytic_plane() -> None:
    """Fronto-parallel plane Z = 10, pure translation: the true depth, poses and flow give ~0."""
    Z, (tx, tz) = 10.0, (0.3, 0.5)
    K = np.array([[0.58 * W, 0, W / 2], [0, 1.92 * H, H / 2], [0, 0, 1]])
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    X, Y = (u - K[0, 2]) * Z / K[0, 0], (v - K[1, 2]) * Z / K[1, 1]
    img_t = texture(X, Y)
    img_t1 = texture((u - K[0, 2]) * (Z + tz) / K[0, 0] - tx, (v - K[1, 2]) * (Z + tz) / K[1, 1])
    flow = np.stack([K[0, 0] * (X + tx) / (Z + tz) + K[0, 2] - u, K[1, 1] * Y / (Z + tz) + K[1, 2] - v])
    f = lambda a: torch.from_numpy(np.ascontiguousarray(a)).float()
    frames_t, frames_t1, Kt = f(img_t[None]), f(img_t1[None]), f(K[None])
    labels = torch.zeros(1, H, W, dtype=torch.long)
    labels[0, :, W // 2:] = 1  # two regions sharing the same motion
    rb = build_region_batch(frames_t, frames_t1, masks_from_labels(labels))
    cfg = JointLossConfig(min_depth=0.1, max_depth=100.0)

    def disp(z: float) -> torch.Tensor:
        return torch.full((2, 1, H, W), (1 / z - 1 / cfg.max_depth) / (1 / cfg.min_depth - 1 / cfg.max_depth))

    def outputs(flow_offset: float) -> JointOutputs:
        pose_f = torch.tensor([[0, 0, 0, tx, 0, tz]] * 2, dtype=torch.float32)
        pose_b = torch.tensor([[0, 0, 0, -tx, 0, -tz]] * 2, dtype=torch.float32)
        return JointOutputs(disp_t=[disp(Z)], disp_t1=[disp(Z + tz)], pose_fwd=pose_f, pose_bwd=pose_b,
                            flows=[f(flow[None]) + flow_offset])

    obj = joint_objectives(outputs(0.0), frames_t, frames_t1, Kt, rb, cfg)
    assert obj.terms["flow_dp"] < 1e-3 and obj.terms["flow_net"] < 1e-3
    # border columns of each region see the other through SSIM's window; they share the motion, so ~0
    assert obj.terms["ph"] < 5e-3
    assert torch.allclose(obj.depth, torch.full((1, 1, H, W), Z), rtol=1e-4)
    assert np.abs(obj.synth_flow[0].numpy() - flow).max() < 1e-3
    off = joint_objectives(outputs(0.6), frames_t, frames_t1, Kt, rb, cfg)  # flow off by (0.6, 0.6)
    assert off.terms["flow_dp"] == pytest.approx(0.6 * 2 ** 0.5, abs=1e-3)
    assert off.terms["flow_net"] == pytest.approx(0.6 * 2 ** 0.5, abs=1e-3)
    assert off.depth_pose.item() == pytest.approx(obj.terms["ph"] + 0.1 * 0.6 * 2 ** 0.5, abs=1e-3)


def test_flow_target_replaces_the_flownet_output_for_depth_and_pose_only() -> None:
    """``flow_target`` (e.g. cached DIS flow) is exactly what DepthNet/PoseNet's L_flow compares the
    synthesised flow with; the FlowNet's own objective still uses its output."""
    torch.manual_seed(0)
    nets = JointNets(ModelConfig.from_dict(TINY))
    frames_t, frames_t1, labels, K = batch()
    rb = build_region_batch(frames_t, frames_t1, masks_from_labels(labels))
    out = joint_forward(nets, frames_t, frames_t1, rb.images_t, rb.images_t1)
    target = torch.randn(2, 2, H, W, generator=torch.Generator().manual_seed(1))
    with_target = joint_objectives(out, frames_t, frames_t1, K, rb, flow_target=target)
    swapped = JointOutputs(out.disp_t, out.disp_t1, out.pose_fwd, out.pose_bwd, [target] + out.flows[1:])
    reference = joint_objectives(swapped, frames_t, frames_t1, K, rb)
    default = joint_objectives(out, frames_t, frames_t1, K, rb)
    assert torch.allclose(with_target.depth_pose, reference.depth_pose, rtol=0, atol=1e-6)
    assert abs(with_target.terms["flow_dp"] - default.terms["flow_dp"]) > 0.1
    assert torch.equal(with_target.flow, default.flow)  # the FlowNet's objective is unchanged
    assert grads(with_target.depth_pose, nets.flow) == [None] * len(list(nets.flow.parameters())) or \
        not nonzero(grads(with_target.depth_pose, nets.flow))
