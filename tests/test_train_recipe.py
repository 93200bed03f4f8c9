"""The small-budget recipe's switches: auto-mask inside L_ph and L_flow, depth trained by the static
region only, the weight average (EMA) and the cosine lr schedule."""

from __future__ import annotations

import math

import pytest
import torch

from jdof_pipe.losses import JointLossConfig, build_region_batch, joint_objectives, masks_from_labels
from jdof_pipe.losses.photometric import photometric_error, region_photometric_loss
from jdof_pipe.models import JointNets, ModelConfig, joint_forward
from jdof_pipe.models.joint import JointOutputs
from jdof_pipe.train.checkpointing import final_payload
from jdof_pipe.train.ema import WeightAverage, maybe_average
from jdof_pipe.train.optim import cosine_factor
from tests.helpers import TINY_NETS

TINY = TINY_NETS
H, W = 32, 64
K1 = torch.tensor([[[0.58 * W, 0, W / 2], [0, 1.92 * H, H / 2], [0, 0, 1]]])


def _frames() -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(3)
    a = torch.rand(1, 3, H, W, generator=g)
    return a, torch.roll(a, shifts=2, dims=3)


def test_automask_drops_pixels_that_move_with_the_camera() -> None:
    """Identical frames (a camera standing still, or a car at the ego speed): every pixel's unwarped
    error is 0, so with a forward pose no warped error beats it and the auto-masked loss is 0,
    while the plain loss is not."""
    a = torch.rand(1, 3, H, W, generator=torch.Generator().manual_seed(1))
    depth = torch.full((1, 1, H, W), 5.0)
    T = torch.eye(4).unsqueeze(0).clone()
    T[0, 2, 3] = -1.0  # 1 m forward
    Ti = torch.linalg.inv(T)
    mask = torch.ones(1, 1, H, W)
    plain = region_photometric_loss(a, a, depth, depth, T, Ti, K1, mask, mask)
    masked = region_photometric_loss(a, a, depth, depth, T, Ti, K1, mask, mask, automask=True)
    assert float(plain) > 0.05
    assert float(masked) == 0.0


def test_a_shared_unwarped_error_gives_the_loss_computed_inside() -> None:
    """joint_objectives computes the auto-mask's unwarped error once per sample and indexes it for
    every region copy and scale; passed in, it gives the loss region_photometric_loss computes itself."""
    a, b = _frames()
    depth = torch.full((3, 1, H, W), 5.0)
    T = torch.eye(4).repeat(3, 1, 1)
    T[:, 0, 3] = torch.tensor([2.0, 1.0, -1.0]) * 5.0 / float(K1[0, 0, 0])
    Ti = torch.linalg.inv(T)
    frames_t, frames_t1 = torch.cat((a, b)), torch.cat((b, a))
    idx = torch.tensor([0, 0, 1])  # two region copies of sample 0, one of sample 1
    masks = torch.rand(3, 1, H, W, generator=torch.Generator().manual_seed(4)).round()
    ft, ft1, Kn = frames_t[idx], frames_t1[idx], K1.expand(3, -1, -1)
    inside = region_photometric_loss(ft, ft1, depth, depth, T, Ti, Kn, masks, masks, automask=True)
    shared = photometric_error(frames_t, frames_t1)[idx]
    given = region_photometric_loss(ft, ft1, depth, depth, T, Ti, Kn, masks, masks, automask=True, identity=shared)
    assert torch.equal(inside, given) and float(inside.min()) > 0


def test_automask_keeps_pixels_the_warp_explains() -> None:
    """Frame t+1 is frame t shifted by 2 px; a pose that reproduces the shift (a translation along x
    at depth 5 m: 2 px = fx * tx / 5) matches better than the unwarped frame on textured pixels, so
    the auto-mask keeps them: the masked loss equals the plain one up to the few pixels where the
    unwarped frame happens to match better."""
    a, b = _frames()
    depth = torch.full((1, 1, H, W), 5.0)
    T = torch.eye(4).unsqueeze(0).clone()
    T[0, 0, 3] = 2.0 * 5.0 / float(K1[0, 0, 0])
    Ti = torch.linalg.inv(T)
    mask = torch.ones(1, 1, H, W)
    plain = float(region_photometric_loss(a, b, depth, depth, T, Ti, K1, mask, mask))
    masked = float(region_photometric_loss(a, b, depth, depth, T, Ti, K1, mask, mask, automask=True))
    assert plain < 0.05
    assert masked <= plain + 1e-6


def _camera_pair() -> tuple[JointOutputs, torch.Tensor, torch.Tensor, torch.Tensor]:
    """A scene the ego-motion explains except a "lead car" box that moves with the camera.

    Frame t+1 is frame t shifted 2 px right (a translation along x at depth 5 m) except in rows
    8-16, columns 16-32, where it equals frame t. Rows 20-28, columns 36-52 are textureless in both
    frames. The outputs: depth 5 m everywhere (one scale), the pose that makes the 2 px shift.
    Returns the outputs, both frames and the synthesised-flow target the 2 px shift gives."""
    g = torch.Generator().manual_seed(5)
    a = torch.rand(1, 3, H, W, generator=g)
    a[:, :, 20:28, 36:52] = 0.5
    b = torch.roll(a, shifts=2, dims=3)
    b[:, :, 8:16, 16:32] = a[:, :, 8:16, 16:32]
    b[:, :, 20:28, 36:52] = 0.5
    cfg = JointLossConfig()
    disp = torch.full((1, 1, H, W), (1 / 5.0 - 1 / cfg.max_depth) / (1 / cfg.min_depth - 1 / cfg.max_depth))
    tx = 2.0 * 5.0 / float(K1[0, 0, 0])
    out = JointOutputs(disp_t=[disp], disp_t1=[disp.clone()], pose_fwd=torch.tensor([[0, 0, 0, tx, 0, 0.0]]),
                       pose_bwd=torch.tensor([[0, 0, 0, -tx, 0, 0.0]]), flows=[torch.zeros(1, 2, H, W)])
    shift = torch.zeros(1, 2, H, W)
    shift[:, 0] = 2.0
    return out, a, b, shift


def _flow_mask(out: JointOutputs, a: torch.Tensor, b: torch.Tensor, regions, cfg: JointLossConfig) -> torch.Tensor:
    """``(H, W)`` bool: where the DepthNet/PoseNet's L_flow counts under ``cfg``."""
    from jdof_pipe.geometry.pose import pose_vec_to_mat
    from jdof_pipe.losses.photometric import bilateral_errors
    from jdof_pipe.losses.routing import _flow_valid
    from jdof_pipe.models.depth import disp_to_depth

    depth = disp_to_depth(out.disp_t[0], cfg.min_depth, cfg.max_depth)[1]
    e = bilateral_errors(a, b, depth, depth, pose_vec_to_mat(out.pose_fwd), pose_vec_to_mat(out.pose_bwd), K1,
                         regions.masks_t, regions.masks_t1)
    covered = torch.ones(1, 1, H, W, dtype=torch.bool)
    return _flow_valid(covered, e, photometric_error(a, b).detach(), regions, cfg)[0, 0]


def test_flow_automask_leaves_out_what_moves_with_the_camera() -> None:
    """The target (say DIS) shows the lead-car box still and the textureless box 1 px off. Plain
    L_flow counts both boxes; with flow_automask the lead car, which the ego warp explains worse
    than no warp, is left out, while the textureless box (the two errors tie) and the rest of the
    frame (the warp explains it) keep their L_flow."""
    out, a, b, shift = _camera_pair()
    regions = build_region_batch(a, b, masks_from_labels(torch.zeros(1, H, W, dtype=torch.long)))
    target = shift.clone()
    target[:, 0, 8:16, 16:32] = 0.0        # lead car: still in the target, 2 px off the synthesis
    target[:, 0, 20:28, 36:52] = 1.0       # textureless: 1 px off
    synth = joint_objectives(out, a, b, K1, regions, JointLossConfig()).synth_flow
    assert torch.allclose(synth, shift, atol=1e-3)  # the pose and depth make the 2 px shift
    plain = joint_objectives(out, a, b, K1, regions, JointLossConfig(), flow_target=target).terms["flow_dp"]
    assert plain == pytest.approx((2.0 * 128 + 1.0 * 128) / (H * W), rel=1e-3)
    cfg = JointLossConfig(flow_automask=0.02)
    keep = _flow_mask(out, a, b, regions, cfg)
    car, flat = keep[8:16, 16:32], keep[20:28, 36:52]
    outside = keep.sum() - car.sum() - flat.sum()
    assert car.float().mean() < 0.15 and flat.float().mean() > 0.98
    assert outside / (H * W - 256) > 0.95
    masked = joint_objectives(out, a, b, K1, regions, cfg, flow_target=target).terms["flow_dp"]
    assert masked == pytest.approx(float(2.0 * car.sum() + 1.0 * flat.sum()) / float(keep.sum()), rel=1e-3)
    # inside the textureless box the unwarped error is 0, a tie the strict auto-mask of L_ph drops
    assert not (photometric_error(a, b)[0, 0, 21:27, 37:51] > 0).any()


def _scene():
    """Seeded tiny nets, two frames and a region batch with one dynamic box (region 1)."""
    torch.manual_seed(0)
    nets = JointNets(ModelConfig.from_dict(TINY))
    a, b = _frames()
    labels = torch.zeros(1, H, W, dtype=torch.long)
    labels[0, 8:24, 20:44] = 1
    return nets, a, b, build_region_batch(a, b, masks_from_labels(labels))


def _objective(config: JointLossConfig) -> tuple[JointNets, torch.Tensor]:
    nets, a, b, regions = _scene()
    out = joint_forward(nets, a, b, regions.images_t, regions.images_t1)
    obj = joint_objectives(out, a, b, K1, regions, config)
    return nets, obj.depth_pose


def test_dynamic_depth_false_cuts_only_the_dynamic_regions_depth_gradient() -> None:
    """Without dynamic_depth the DepthNet's gradient is the one of the static region's terms only:
    the depth of a region with its own pose is fixed only up to scale. The PoseNet still learns
    from every region."""
    nets, full = _objective(JointLossConfig())
    g_full = torch.autograd.grad(full, list(nets.depth.parameters()), retain_graph=True)
    nets2, cut = _objective(JointLossConfig(dynamic_depth=False))
    g_cut = torch.autograd.grad(cut, list(nets2.depth.parameters()), retain_graph=True)
    g_pose = torch.autograd.grad(cut, list(nets2.pose.parameters()))
    assert float(full.detach()) == pytest.approx(float(cut.detach()))  # same value, other gradient
    diff = sum(float((x - y).abs().sum()) for x, y in zip(g_full, g_cut))
    assert diff > 1e-6
    assert any(float(g.abs().sum()) > 0 for g in g_cut)
    assert any(float(g.abs().sum()) > 0 for g in g_pose)


def test_weight_average_follows_the_ema_formula() -> None:
    torch.manual_seed(0)
    nets = JointNets(ModelConfig.from_dict(TINY))
    assert maybe_average(nets, 0.0) is None
    ema = WeightAverage(nets, 0.9)
    p0 = next(nets.depth.parameters()).detach().clone()
    with torch.no_grad():
        for p in nets.parameters():
            p.add_(1.0)
    ema.update(nets)
    ema.update(nets)
    avg = next(ema.nets.depth.parameters())
    # two steps towards p0 + 1 from p0: p0 + (1 - 0.9**2)
    assert torch.allclose(avg, p0 + (1 - 0.81), atol=1e-6)
    assert not avg.requires_grad
    restored = WeightAverage(JointNets(ModelConfig.from_dict(TINY)), 0.9)
    restored.load_state_dict(ema.state_dict())
    assert torch.equal(next(restored.nets.depth.parameters()), avg)


def test_final_checkpoint_hands_on_the_average() -> None:
    payload = {"models": {"depth": "raw"}, "ema": {"depth": "avg"}, "state": {}}
    out = final_payload(payload)
    assert out["models"] == {"depth": "avg"} and out["raw_models"] == {"depth": "raw"} and "ema" not in out
    assert final_payload({"models": {"depth": "raw"}}) == {"models": {"depth": "raw"}}


def test_cosine_factor() -> None:
    assert cosine_factor(0, 8) == 1.0
    assert cosine_factor(4, 8) == pytest.approx(0.5)
    assert cosine_factor(8, 8) == pytest.approx(0.0, abs=1e-12)
    assert cosine_factor(2, 8) == pytest.approx(0.5 * (1 + math.cos(math.pi / 4)))


def test_full_depth_input_gives_every_region_its_samples_full_frame_depth() -> None:
    """depth_input full: one DepthNet pass on the B full frames; each region copy reads its sample's
    disparity (the same map for every region of a sample), not the masked copy's."""
    nets, a, b, regions = _scene()
    out = joint_forward(nets, a, b, regions.images_t, regions.images_t1, regions.sample_index)
    with torch.no_grad():
        ref = nets.depth(torch.cat((a, b)))
        masked = nets.depth(torch.cat((regions.images_t, regions.images_t1)))
    assert len(out.disp_t) == len(ref)
    for s, d in enumerate(ref):
        assert torch.allclose(out.disp_t[s], d[:1].expand_as(out.disp_t[s]))
        assert torch.allclose(out.disp_t1[s], d[1:].expand_as(out.disp_t1[s]))
    assert not torch.allclose(out.disp_t[0][1], masked[0][1])  # the dynamic copy's own pass differs


def test_min_reprojection_weight_averages_over_the_static_pixels_only() -> None:
    """mask_dynamic: monodepth2's per-pixel minimum is averaged over the weighted (static) pixels; a
    'moving' pixel with a huge error then changes nothing."""
    from jdof_pipe.losses import md2_reprojection_error, min_reprojection_loss

    target = torch.zeros(1, 3, 4, 4)
    warped = torch.zeros(1, 3, 4, 4)
    warped[..., 0, 0] = 1.0           # one pixel reprojects badly (a moving car under the ego-motion)
    weight = torch.ones(1, 1, 4, 4)
    weight[..., 0, 0] = 0.0
    plain, _ = min_reprojection_loss(target, [warped])
    masked, _ = min_reprojection_loss(target, [warped], weight=weight)
    err = md2_reprojection_error(warped, target)
    assert float(plain) == pytest.approx(float(err.mean()))
    assert float(masked) == pytest.approx(float(err[weight > 0].mean()))
    assert float(masked) < float(plain)


def test_mask_dynamic_adds_the_masks_input_to_monodepth2() -> None:
    from stages.train import PARAMS, _inputs

    params = {k: p.default for k, p in PARAMS.items()}
    assert _inputs({**params, "method": "monodepth2"}, None) == {"shards": "shard"}  # type: ignore[arg-type]
    assert _inputs({**params, "method": "monodepth2", "mask_dynamic": True}, None)["masks"] == "segment"  # type: ignore[arg-type]


def test_refresh_flow_dis_and_backward_are_keyed_only_when_set_and_need_rigid_mode(tmp_path) -> None:
    import yaml

    from jdof_pipe.errors import UserError
    from jdof_pipe.manifest import load_manifest
    from jdof_pipe.registry import Registry
    from jdof_pipe.resolve import resolve

    def node(train: dict):
        body = {"cache_root": "c", "datasets": {"synthetic": {"format": "synth"}},
                "stages": {"segment": {"params": {"mode": "paper"}}, "train": {"params": train}}}
        (tmp_path / "m.yaml").write_text(yaml.safe_dump(body))
        reg = Registry.from_entry_points()
        return resolve(load_manifest(tmp_path / "m.yaml", reg), reg, ["train"])["train"]

    plain, same = node({}), node({"refresh_flow": "flownet"})
    dis = node({"refresh_mode": "rigid", "refresh_flow": "dis"})
    assert plain.key == same.key != node({"refresh_mode": "rigid"}).key != dis.key
    assert dis.extra["refresh_flow"] == "dis" and "refresh_flow" not in plain.extra
    with pytest.raises(UserError, match="refresh_flow: dis needs refresh_mode: rigid"):
        node({"refresh_flow": "dis"})
    both = node({"refresh_mode": "rigid", "refresh_flow": "dis", "refresh_backward": True})
    assert node({"refresh_mode": "rigid", "refresh_flow": "dis", "refresh_backward": False}).key == dis.key != both.key
    assert both.extra["refresh_backward"] is True and "refresh_backward" not in dis.extra
    with pytest.raises(UserError, match="refresh_backward: true needs refresh_mode: rigid"):
        node({"refresh_backward": True})


def test_flow_valid_leaves_out_what_the_target_does_not_confirm() -> None:
    """L_flow against a target that is 2 px off in one box: with flow_valid False on that box (the
    flow entry's forward-backward check failed there) the term is the error of the other pixels,
    i.e. 0; the FlowNet's own loss is unchanged."""
    out, a, b, shift = _camera_pair()
    regions = build_region_batch(a, b, masks_from_labels(torch.zeros(1, H, W, dtype=torch.long)))
    target = shift.clone()
    target[:, 0, 8:16, 16:32] = 0.0                                   # 2 px off the synthesis
    valid = torch.ones(1, 1, H, W, dtype=torch.bool)
    plain = joint_objectives(out, a, b, K1, regions, JointLossConfig(), flow_target=target, flow_valid=valid)
    assert plain.terms["flow_dp"] == pytest.approx(2.0 * 128 / (H * W), rel=1e-3)
    valid[:, :, 8:16, 16:32] = False
    masked = joint_objectives(out, a, b, K1, regions, JointLossConfig(), flow_target=target, flow_valid=valid)
    assert masked.terms["flow_dp"] == pytest.approx(0.0, abs=1e-4)
    assert masked.terms["flow_net"] == pytest.approx(plain.terms["flow_net"])
    valid[:, :, :, :8] = False                                        # and 2 px off in half the box
    target[:, 0, 8:16, 16:24] = 0.0
    valid[:, :, 8:16, 16:24] = True
    half = joint_objectives(out, a, b, K1, regions, JointLossConfig(), flow_target=target, flow_valid=valid)
    assert half.terms["flow_dp"] == pytest.approx(2.0 * 64 / (H * W - 64 - 8 * H), rel=1e-3)
