"""The monodepth2 baseline's BiE switch (the ablation's "M (w/o BiE)" row): one source frame, t+1."""

from __future__ import annotations

import torch

from jdof_pipe.models import JointNets
from jdof_pipe.train.baseline import md2_objectives
from jdof_pipe.train.batch import Batch
from jdof_pipe.train.config import TrainConfig
from jdof_pipe.train.nets import plain
from jdof_pipe.train.step import objectives
from stages.train import STAGE
from tests.helpers import TINY_NETS

TINY = TINY_NETS
H, W = 32, 48


def _cfg(bilateral: bool) -> TrainConfig:
    return TrainConfig.from_params({**STAGE.defaults(), "models": TINY, "batch_size": 2, "method": "monodepth2",
                                    "bilateral": bilateral})


def _frames():
    g = torch.Generator().manual_seed(3)
    cur = torch.rand(2, 3, H, W, generator=g)
    other1, other2 = torch.rand(2, 3, H, W, generator=g), torch.rand(2, 3, H, W, generator=g)
    K = torch.tensor([[0.58 * W, 0, W / 2], [0, 1.92 * H, H / 2], [0, 0, 1]]).expand(2, 3, 3).contiguous()
    return cur, other1, other2, K


def _nets(cfg: TrainConfig):
    torch.manual_seed(0)
    return plain(JointNets(cfg.models))


def test_without_bie_only_frame_t_plus_1_is_a_source() -> None:
    cur, o1, o2, K = _frames()
    for bilateral in (False, True):
        cfg = _cfg(bilateral)
        nets = _nets(cfg)
        prev_static = objectives(nets, Batch(cur.clone(), cur, o1, K, None, ["a", "b"]), cfg)[0].terms["ph"]
        next_static = objectives(nets, Batch(o1, cur, cur.clone(), K, None, ["a", "b"]), cfg)[0].terms["ph"]
        # an unwarped source equal to frame t wins the per-pixel minimum (auto-mask) everywhere:
        assert abs(next_static) < 1e-4, bilateral
        if bilateral:
            assert abs(prev_static) < 1e-4  # monodepth2: t-1 is a source too
        else:
            assert prev_static > 0.05  # without BiE, t-1 is never read


def test_without_bie_the_loss_ignores_t_minus_1_and_posenet_sees_only_t_t1_pairs() -> None:
    cur, o1, o2, K = _frames()
    cfg = _cfg(False)
    nets = _nets(cfg)
    seen: list[tuple[int, ...]] = []
    hook = nets.pose.register_forward_hook(lambda m, inp, out: seen.append(tuple(inp[0].shape)))
    terms = []
    for prev in (o1, o2):
        torch.manual_seed(9)  # the auto-mask's tie-breaking noise
        terms.append(md2_objectives(nets, Batch(prev, cur, o2, K, None, ["a", "b"]), cfg.loss_config(),
                                    bilateral=False).terms)
    hook.remove()
    assert terms[0] == terms[1]
    assert seen == [(2, 6, H, W)] * 2  # B pairs (t, t+1), not 2B
    torch.manual_seed(9)
    both = md2_objectives(nets, Batch(o1, cur, o2, K, None, ["a", "b"]), cfg.loss_config(), bilateral=True)
    assert both.terms["ph"] != terms[0]["ph"]


def test_bilateral_true_is_the_unchanged_monodepth2_objective() -> None:
    cur, o1, o2, K = _frames()
    cfg = _cfg(True)
    nets = _nets(cfg)
    batch = Batch(o1, cur, o2, K, None, ["a", "b"])
    torch.manual_seed(4)
    default = md2_objectives(nets, batch, cfg.loss_config())
    torch.manual_seed(4)
    routed = objectives(nets, batch, cfg)[0]
    assert default.terms == routed.terms
    assert torch.equal(default.synth_flow, routed.synth_flow)
