"""The training step and its parts: optimisers, region batching, bilateral switch, the monodepth2
baseline, checkpoint round trip (in-process exact resume), metrics log and curves."""

from __future__ import annotations

import csv
from pathlib import Path

import cv2
import pytest
import torch
import torch.nn.functional as F

from jdof_pipe.geometry import pose_vec_to_mat, warp_by_depth_pose
from jdof_pipe.losses import build_region_batch, masked_mean, masks_from_labels, photometric_error
from jdof_pipe.models import JointNets, disp_to_depth, joint_forward
from jdof_pipe.train.batch import Batch
from jdof_pipe.train.checkpointing import load_work, restore, save_work, train_payload
from jdof_pipe.train.config import TrainConfig
from jdof_pipe.train.metrics_log import COLUMNS, MetricsLog, read_metrics
from jdof_pipe.train.nets import plain
from jdof_pipe.train.optim import build_optimizers, learning_rates, step_schedulers
from jdof_pipe.train.plots import PANEL, draw_curves
from jdof_pipe.train.rng import capture_rng, restore_rng
from jdof_pipe.train.state import TrainState
from jdof_pipe.train.step import objectives, paper_objectives, train_step
from stages.train import STAGE
from tests.helpers import TINY_NETS

TINY = TINY_NETS
H, W = 32, 48


def config(**kw) -> TrainConfig:
    params = {**STAGE.defaults(), "models": TINY, "batch_size": 2, **kw}
    return TrainConfig.from_params(params)


def make_batch(seed: int = 0, labels: torch.Tensor | None = None) -> Batch:
    g = torch.Generator().manual_seed(seed)
    cur = torch.rand(2, 3, H, W, generator=g)
    prev, nxt = torch.roll(cur, 1, dims=3), torch.roll(cur, -1, dims=3)
    if labels is None:
        labels = torch.zeros(2, H, W, dtype=torch.long)
        labels[0, 4:14, 6:20] = 1
        labels[0, 18:, 30:] = 2
    K = torch.tensor([[0.58 * W, 0, W / 2], [0, 1.92 * H, H / 2], [0, 0, 1]]).expand(2, 3, 3).contiguous()
    return Batch(prev, cur, nxt, K, labels, ["a", "b"])


def nets_for(cfg: TrainConfig, seed: int = 0) -> JointNets:
    torch.manual_seed(seed)
    return JointNets(cfg.models)


@pytest.mark.filterwarnings("ignore:Detected call of:UserWarning")
def test_three_optimisers_with_their_lrs_and_step_decay() -> None:
    cfg = config(lr_depth=3e-3, lr_pose=2e-4, lr_flow=5e-3, lr_step_epochs=20, lr_gamma=0.1)
    nets = nets_for(cfg)
    optims, scheds = build_optimizers(nets, cfg)
    for name in ("depth", "pose", "flow"):
        held = {id(p) for g in optims[name].param_groups for p in g["params"]}
        assert held == {id(p) for p in getattr(nets, name).parameters()}
    expected = {"lr_depth": 3e-3, "lr_pose": 2e-4, "lr_flow": 5e-3}
    seen = []
    for _ in range(41):
        seen.append(learning_rates(optims))
        step_schedulers(scheds)
    for epoch, factor in ((0, 1.0), (19, 1.0), (20, 0.1), (39, 0.1), (40, 0.01)):
        for k, v in expected.items():
            assert seen[epoch][k] == pytest.approx(v * factor, rel=1e-12), (epoch, k)


def test_refresh_cadence() -> None:
    assert [e for e in range(9) if config(refresh_every=3).refreshes_at(e)] == [3, 6]
    assert not any(config(refresh_every=0).refreshes_at(e) for e in range(9))
    assert not any(config(refresh_every=1, method="monodepth2").refreshes_at(e) for e in range(9))


def test_all_region_copies_go_through_one_forward_per_network() -> None:
    cfg = config()
    nets = nets_for(cfg)
    calls: dict[str, list[int]] = {"depth": [], "pose": [], "flow": []}
    for name in calls:
        getattr(nets, name).register_forward_hook(lambda m, inp, out, n=name: calls[n].append(inp[0].shape[0]))
    obj, n = paper_objectives(plain(nets), make_batch(), cfg.loss_config())
    assert n == 4  # sample 0: primary + 2 dynamic regions; sample 1: primary only
    assert calls == {"depth": [8], "pose": [8], "flow": [2]}  # 2N copies (t and t+1), 2N pairs, B pairs
    assert torch.isfinite(obj.depth_pose) and torch.isfinite(obj.flow)


def test_unilateral_keeps_exactly_the_forward_term() -> None:
    cfg = config(bilateral=False)
    nets = nets_for(cfg)
    labels = torch.zeros(2, H, W, dtype=torch.long)  # one region per sample: masks are all ones
    batch = make_batch(labels=labels)
    obj, _ = paper_objectives(plain(nets), batch, cfg.loss_config(), bilateral=False)
    with torch.no_grad():  # the forward term by hand from the same network outputs
        rb = build_region_batch(batch.cur, batch.next, masks_from_labels(labels))
        out = joint_forward(nets, batch.cur, batch.next, rb.images_t, rb.images_t1)
        T = pose_vec_to_mat(out.pose_fwd)
        terms = []
        for d in out.disp_t:
            _, depth = disp_to_depth(F.interpolate(d, size=(H, W), mode="bilinear", align_corners=False),
                                     cfg.models.min_depth, cfg.models.max_depth)
            warped, valid = warp_by_depth_pose(batch.next, depth, T, batch.K)
            terms.append(masked_mean(photometric_error(batch.cur, warped), valid.float()).mean())
        expected = float(torch.stack(terms).mean())
    assert obj.terms["ph"] == pytest.approx(expected, rel=1e-5)
    bi, _ = paper_objectives(plain(nets), batch, cfg.loss_config(), bilateral=True)
    assert bi.terms["ph"] > obj.terms["ph"] * 1.5  # the backward term is of the same size


def test_paper_method_without_labels_is_a_user_error() -> None:
    from jdof_pipe.errors import UserError

    cfg = config()
    batch = make_batch()
    batch.labels = None
    with pytest.raises(UserError, match="labels"):
        paper_objectives(plain(nets_for(cfg)), batch, cfg.loss_config())


def test_monodepth2_uses_both_neighbours_with_automask() -> None:
    cfg = config(method="monodepth2")
    nets = plain(nets_for(cfg))
    g = torch.Generator().manual_seed(5)
    cur = torch.rand(2, 3, H, W, generator=g)
    other1, other2 = torch.rand(2, 3, H, W, generator=g), torch.rand(2, 3, H, W, generator=g)
    K = make_batch().K
    static_prev = objectives(nets, Batch(cur.clone(), cur, other1, K, None, ["a", "b"]), cfg)[0]
    static_next = objectives(nets, Batch(other1, cur, cur.clone(), K, None, ["a", "b"]), cfg)[0]
    moving = objectives(nets, Batch(other1, cur, other2, K, None, ["a", "b"]), cfg)[0]
    # an unwarped neighbour equal to frame t wins the per-pixel minimum everywhere (auto-mask):
    assert abs(static_prev.terms["ph"]) < 1e-4 and abs(static_next.terms["ph"]) < 1e-4
    assert moving.terms["ph"] > 0.05
    assert moving.terms["smooth"] > 0 and moving.terms["flow_net"] >= 0


def test_train_step_lr_zero_freezes_exactly_that_network() -> None:
    batch = make_batch()
    for frozen, kw in (("flow", {"lr_flow": 0.0}), ("depth", {"lr_depth": 0.0}), ("pose", {"lr_pose": 0.0})):
        cfg = config(**kw)
        nets = nets_for(cfg)
        before = {n: [p.detach().clone() for p in getattr(nets, n).parameters()] for n in ("depth", "pose", "flow")}
        optims, _ = build_optimizers(nets, cfg)
        terms = train_step(plain(nets), optims, batch, cfg)
        assert set(terms) >= {"ph", "flow_dp", "flow_net", "total", "regions_per_sample"}
        for n, old in before.items():
            same = all(torch.equal(a, b) for a, b in zip(old, getattr(nets, n).parameters()))
            assert same == (n == frozen), (frozen, n)


def test_checkpoint_round_trip_continues_bit_exactly(tmp_path: Path) -> None:
    cfg = config(method="monodepth2")  # uses the torch RNG (auto-mask tie noise)
    batches = [make_batch(seed=s) for s in range(4)]

    def fresh():
        nets = nets_for(cfg, seed=1)
        return (nets, *build_optimizers(nets, cfg))

    nets, optims, scheds = fresh()
    torch.manual_seed(7)
    for b in batches[:2]:
        train_step(plain(nets), optims, b, cfg)
    step_schedulers(scheds)
    state = TrainState(epoch=1, step=2, mask_key="abc", mask_history={"0": "abc"}, metrics_rows=2)
    save_work(tmp_path, train_payload(nets, optims, scheds, state, [capture_rng()], cfg))
    for b in batches[2:]:
        train_step(plain(nets), optims, b, cfg)

    nets2, optims2, scheds2 = fresh()
    torch.manual_seed(12345)  # a different stream: the checkpoint's must win
    payload = load_work(tmp_path)
    assert payload is not None
    assert restore(payload, nets2, optims2, scheds2, tmp_path) == state
    restore_rng(payload["rng"][0])
    for b in batches[2:]:
        train_step(plain(nets2), optims2, b, cfg)
    for a, b in zip(nets.state_dict().values(), nets2.state_dict().values()):
        assert torch.equal(a, b)
    assert learning_rates(optims2) == learning_rates(optims)


def test_metrics_log_drops_rows_past_the_checkpoint(tmp_path: Path) -> None:
    path = tmp_path / "metrics.csv"
    rows = [{"epoch": 0, "step": i + 1, "ph": 0.5 / (i + 1), "mask_entry": "k0"} for i in range(5)]
    log = MetricsLog(path)
    for r in rows:
        log.append(r)
    log.close()
    log = MetricsLog(path, keep=3)  # a resume from the checkpoint taken after row 3
    log.append({"epoch": 0, "step": 4, "ph": 0.125, "mask_entry": "k1"})
    log.close()
    back = read_metrics(path)
    assert [r["step"] for r in back] == [1, 2, 3, 4]
    assert [r["ph"] for r in back] == [0.5, 0.25, 0.5 / 3, 0.125]
    assert [r["mask_entry"] for r in back] == ["k0", "k0", "k0", "k1"]
    with open(path, newline="") as f:
        assert tuple(next(csv.reader(f))) == COLUMNS


def test_curves_png_has_a_coloured_curve_per_panel(tmp_path: Path) -> None:
    rows = [{"step": i + 1, "epoch": i // 10, "a": 1.0 / (i + 1), "b": float(i % 7), "c": 2.0,
             "mask_entry": "x" if i < 15 else "y"} for i in range(30)]
    draw_curves(rows, tmp_path / "c.png", ["a", "b", "c"])
    img = cv2.imread(str(tmp_path / "c.png"))
    assert img.shape == (2 * PANEL[0], 2 * PANEL[1], 3)
    for r, c in ((0, 0), (0, 1), (1, 0)):
        panel = img[r * PANEL[0]:(r + 1) * PANEL[0], c * PANEL[1]:(c + 1) * PANEL[1]].astype(int)
        coloured = (panel.max(axis=2) - panel.min(axis=2)) > 60
        assert coloured.sum() > 100, (r, c)
    empty = img[PANEL[0] + 10:, PANEL[1] + 10:]
    assert (empty.min(axis=2) < 200).mean() < 0.01  # the 4th slot of three panels stays blank
    draw_curves(rows, tmp_path / "again.png", ["a", "b", "c"])
    assert (tmp_path / "again.png").read_bytes() == (tmp_path / "c.png").read_bytes()  # no timestamp inside


def test_flow_weight_warmup_ramps_lambda() -> None:
    from jdof_pipe.train.config import TrainConfig
    from stages.train import STAGE

    paper = TrainConfig.from_params(STAGE.defaults())
    assert [paper.flow_weight_at(e) for e in (0.0, 1.0, 3.0)] == [0.1, 0.1, 0.1]
    ramp = TrainConfig.from_params({**STAGE.defaults(), "flow_weight_warmup_epochs": 2})
    assert [ramp.flow_weight_at(e) for e in (0.0, 1.0, 3.0)] == pytest.approx([0.0, 0.05, 0.1])


def test_max_regions_merges_the_smaller_regions_into_the_primary_one() -> None:
    cfg = config(max_regions=1)
    nets = nets_for(cfg)
    batch = make_batch()
    calls: list[int] = []
    nets.depth.register_forward_hook(lambda m, inp, out: calls.append(inp[0].shape[0]))
    obj, n = paper_objectives(plain(nets), batch, cfg.loss_config(), max_regions=cfg.max_regions)
    assert n == 3 and calls == [6]  # sample 0: primary + region 1 (region 2 merged); sample 1: primary
    capped = batch.labels.clone()
    capped[capped == 2] = 0
    ref, _ = paper_objectives(plain(nets), Batch(batch.prev, batch.cur, batch.next, batch.K, capped, batch.keys),
                              cfg.loss_config())
    assert torch.allclose(obj.depth_pose, ref.depth_pose) and torch.allclose(obj.flow, ref.flow)
    assert config().max_regions is None


def test_depth_hold_steps_skip_only_the_depthnets_first_steps() -> None:
    batch = make_batch()
    cfg = config(depth_hold_steps=2)
    nets = nets_for(cfg)
    optims, _ = build_optimizers(nets, cfg)

    def snapshot() -> dict[str, list[torch.Tensor]]:
        return {n: [p.detach().clone() for p in getattr(nets, n).parameters()] for n in ("depth", "pose", "flow")}

    for step, held in ((0, True), (1, True), (2, False)):
        before = snapshot()
        train_step(plain(nets), optims, batch, cfg, step=step)
        for n, old in before.items():
            same = all(torch.equal(a, b) for a, b in zip(old, getattr(nets, n).parameters()))
            assert same == (held and n == "depth"), (step, n)
    assert optims["depth"].state[next(iter(nets.depth.parameters()))]["step"] == 1  # Adam saw one step
    assert [config().holds_depth(0), cfg.holds_depth(1), cfg.holds_depth(2)] == [False, True, False]


def test_pixels_of_no_region_are_in_no_region_copy() -> None:
    """Label 255 (segment param unconfirmed: ignore) is neither static nor dynamic: no region copy
    holds it, so no loss but smoothness sees it, and the region cap does not merge it into region 0."""
    from jdof_pipe.segmentation.regions import IGNORE
    from jdof_pipe.train.step import cap_regions

    labels = make_batch().labels.clone()
    labels[1, 20:30, 0:10] = IGNORE
    masks = masks_from_labels(cap_regions(labels, 1))
    assert masks.shape[1] == 2                                        # primary and region 1 only
    assert (masks[1, :, 20:30, 0:10] == 0).all()                      # in no region
    outside = torch.ones(2, H, W, dtype=torch.bool)
    outside[1, 20:30, 0:10] = False
    assert (masks.sum(dim=1)[outside] == 1).all()                     # every other pixel in one
    cfg = config(max_regions=1)
    nets = nets_for(cfg)
    seen: list[torch.Tensor] = []
    nets.depth.register_forward_hook(lambda m, inp, out: seen.append(inp[0]))
    batch = make_batch()
    ignored = Batch(batch.prev, batch.cur, batch.next, batch.K, labels, batch.keys)
    _, n = paper_objectives(plain(nets), ignored, cfg.loss_config(), max_regions=1)
    assert n == 3 and seen[0].shape[0] == 6                            # the copies of t, then of t+1
    copies = seen[0][[2, 5]]                                           # sample 1's only copy (primary)
    assert (copies[:, :, 20:30, 0:10] == 0).all()                      # blank in it, in t and t+1
    assert (copies[:, :, 20:30, 10:20] != 0).all()                     # beside it sample 1 is seen
    assert (seen[0][0, :, 20:30, 0:10] != 0).all()                     # sample 0's primary has it
