"""Stage ``train``: joint training of DepthNet, PoseNet and FlowNet with periodic mask refresh.

Inputs:    ``shards`` -> the ``shard`` stage's entry; ``masks`` -> the ``segment`` stage's entry
           (the first masks; none for ``method: monodepth2``).
Params:    ``PARAMS`` below (the defaults live here, once). The refresh's ``min_area`` and other
           segmentation settings are the manifest's ``segment`` params.
Outputs:   ``checkpoint.pt``  kind train: the three nets, optimisers, schedulers, RNG, run state
           ``flownet.pt``     kind flownet (for the ``flow`` stage / evaluation)
           ``metrics.csv``    a row per step: loss terms, learning rates, samples/s, data wait, mask entry
           ``curves.png``     loss curves
           ``summary.json``   first/final epoch means, mask entry per epoch, ``produces``: the
                              refreshed [stage, key] entries
Parts:     one, ``model``. ``distributed``: under torchrun every rank trains (DDP), rank 0 commits.
           Resume: work checkpoints in ``<entry>/work/last.pt`` (every ``checkpoint_every`` steps
           and at each epoch end); a rerun after a crash continues from there. SIGUSR2 (SLURM's
           ``--signal``) checkpoints at the next step and exits 75 (``jdof_pipe.train.preempt``).
           ``init_checkpoint``: a fresh run starts from another train checkpoint's weights; its
           sha256 is keyed, not its path (``jdof_pipe.train.init_weights``). ``flownet_init:
           pretrain`` adds the input ``flownet`` -> the ``flow-pretrain`` stage's entry, whose FlowNet
           starts the run (e.g. distilled from DIS: ``objective: distill`` there).
Resources: the whole machine (a GPU on a cluster; ``srun torchrun`` across nodes).
"""

from __future__ import annotations

from typing import Any, Mapping

from jdof_pipe.errors import UserError
from jdof_pipe.segmentation.segment import MODES
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.stage import Context, Param, PartWriter, Resources, Stage
from jdof_pipe.train.init_weights import FLOWNET_INITS
from jdof_pipe.train.refresh_plan import REFRESH_FLOWS, refresh_is_rigid

PARAMS = {
    "method": Param("paper", str, "paper (per-region masks, bilateral L_ph, L_flow) or the monodepth2 "
                    "baseline (no segmentation; min reprojection + auto-mask over t-1 and t+1)",
                    choices=("paper", "monodepth2")),
    "bilateral": Param(True, bool, "paper method: both photometric directions (false: only "
                       "L_pe(I_t, I_t+1->t))"),
    "models": Param("demo", (str, dict), "network widths: a preset name (demo, paper) or a mapping "
                    "for ModelConfig.from_dict"),
    "epochs": Param(40, int, "training epochs", minimum=0),
    "batch_size": Param(8, int, "samples per step and rank", minimum=1),
    "lr_depth": Param(1e-3, float, "DepthNet Adam learning rate", minimum=0),
    "lr_pose": Param(1e-4, float, "PoseNet Adam learning rate", minimum=0),
    "lr_flow": Param(1e-3, float, "FlowNet Adam learning rate", minimum=0),
    "lr_step_epochs": Param(20, int, "every this many epochs all learning rates are multiplied by lr_gamma",
                            minimum=1),
    "lr_gamma": Param(0.1, float, "learning-rate decay factor", minimum=0),
    "lr_schedule": Param("step", str, "step (the paper: x lr_gamma every lr_step_epochs) or cosine (each lr "
                         "falls along a half cosine from its start to 0 over the run's epochs, stepped per epoch)",
                         choices=("step", "cosine")),
    "ema_decay": Param(0.0, float, "exponential moving average of the three nets' weights, updated every step "
                       "with this decay (e.g. 0.98); checkpoint.pt and flownet.pt hold the averaged weights, the "
                       "resume checkpoint both (0 = off, the paper)", minimum=0),
    "automask": Param(False, bool, "paper method: monodepth2's auto-mask inside every region's L_ph (pixels "
                      "the unwarped frame matches better, e.g. what moves with the camera, train nothing)"),
    # keyed through _key_extra when set only: entries trained before it existed keep their keys
    "flow_automask": Param(None, (float, type(None)), "paper method: an auto-mask for the DepthNet/PoseNet's L_flow "
                           "with this margin (L_pe units): a pixel's L_flow counts only where the warped frame's "
                           "error is at most the unwarped one's + margin, so what moves with the camera (a car "
                           "ahead) is no longer dragged towards infinite depth, while textureless pixels (ties) "
                           "keep L_flow (null = off, the paper)", minimum=0, keyed=False),
    "depth_input": Param("masked", str, "paper method: what the DepthNet sees: masked (the paper: each region's "
                         "masked copy) or full (one pass on the full frame, each region reads its pixels: "
                         "the context a region's depth needs, and fewer passes)", choices=("masked", "full")),
    "mask_dynamic": Param(False, bool, "monodepth2 method: leave the mask entry's dynamic regions (label > 0) out of "
                          "its reprojection loss, so moving objects do not train depth under the ego-motion (the "
                          "paper's region idea on monodepth2's loss; adds the masks input)"),
    "dynamic_depth": Param(True, bool, "paper method: the dynamic regions' losses also train the DepthNet "
                           "(the paper). false: their L_ph and L_flow train the PoseNet only (smoothness still "
                           "reaches the DepthNet); a region with its own pose fixes its depth only up to scale"),
    "flow_weight": Param(0.1, float, "lambda: weight of L_flow in the DepthNet/PoseNet objective", minimum=0),
    "flow_weight_warmup_epochs": Param(0, int, "lambda ramps linearly from 0 to flow_weight over this many "
                                       "epochs (0 = the paper: constant lambda)", minimum=0),
    "smoothness_weight": Param(0.0, float, "edge-aware disparity smoothness weight, w / 2**s per scale "
                               "(0 = the paper: none)", minimum=0),
    "flow_target": Param("flownet", str, "target of L_flow for DepthNet/PoseNet: flownet (the paper: the "
                         "FlowNet's output), cached (the flow entry behind the current masks: the flow "
                         "stage's, e.g. DIS, until the first refresh, then the refreshed FlowNet's) or "
                         "initial (the flow stage's entry for the whole run; masks still refresh). cached "
                         "and initial break the cold start where an untrained FlowNet pulls depth and pose "
                         "to zero motion", choices=("flownet", "cached", "initial")),
    "depth_hold_steps": Param(0, int, "the first N optimiser steps train PoseNet and FlowNet only; the DepthNet "
                              "keeps its initial weights while the pose aligns with the L_flow target (0 = the "
                              "paper). Stops an untrained PoseNet's wrong-way translation from driving depth to "
                              "its maximum, where the disparity sigmoid saturates", minimum=0),
    "max_regions": Param(None, (int, type(None)), "paper method: at most this many dynamic regions per "
                         "sample, the largest (smaller ones join the primary region 0); each region costs one "
                         "more masked pass (null = all, the paper)", minimum=0),
    "probe_samples": Param(8, int, "loss probe: every loss term on the first N samples of epoch 0 with the "
                           "first masks, by the initial and the final nets (summary.json 'probe'; 0 = off)",
                           minimum=0),
    "refresh_mode": Param(None, (str, type(None)), "segment mode of the mask refresh (null: the manifest's segment "
                          "params; rigid: the FlowNet's flow against the rigid flow of the current DepthNet + "
                          "PoseNet, which needs depth and pose that have learned)",
                          choices=(None, *MODES)),
    # keyed through _key_extra, and only when not flownet: earlier entries keep their keys
    "refresh_flow": Param("flownet", str, "the flow a refresh segments: flownet (the current FlowNet's, the "
                          "paper) or dis (DIS with the flow stage's settings; refresh_mode rigid only: DIS's "
                          "flow against the rigid flow of the current DepthNet + PoseNet)",
                          choices=REFRESH_FLOWS, keyed=False),
    # keyed through _key_extra, and only when set
    "refresh_backward": Param(False, bool, "refresh_mode rigid: also the flows t -> t-1 (flow param backward), so "
                              "a pixel whose rigid flow or flow t -> t+1 leaves the image is tested against frame t-1",
                              keyed=False),
    "refresh_every": Param(10, int, "refresh the masks from the current FlowNet every N epochs (0 = never)",
                           minimum=0),
    "checkpoint_every": Param(200, int, "work checkpoint every N steps (0 = only at epoch ends)", minimum=0,
                              keyed=False),
    "max_steps_per_epoch": Param(None, (int, type(None)), "cap on steps per epoch (null = whole epoch)",
                                 minimum=1),
    "num_workers": Param(2, int, "DataLoader worker processes per rank", minimum=0, keyed=False),
    "tensorboard": Param("auto", str, "TensorBoard events under the entry (tb/): loss terms, learning rates, the "
                         "probe, and depth/flow/mask images at each refresh; auto = when the tensorboard package "
                         "imports (pip install 'jdof-pipe[tensorboard]')", choices=("auto", "on", "off"), keyed=False),
    "sample_log": Param(False, bool, "write samples.csv: the key of every sample each step trained on, per rank "
                        "(an audit of the data order, e.g. across an elastic resume)", keyed=False),
    "device": Param("auto", str, "auto (cuda when available), cpu or cuda", choices=("auto", "cpu", "cuda"),
                    keyed=False),
    "amp": Param(True, bool, "bf16 autocast and channels_last on GPU (ignored on CPU)", keyed=False),
    "compile": Param(False, bool, "torch.compile the three nets (nn.Module.compile: the first steps compile, "
                     "minutes; checkpoints are unchanged)", keyed=False),
    "seed_offset": Param(0, int, "added to the manifest seed for init, data order and noise"),
    "flownet_init": Param("random", str, "the FlowNet's initial weights: random (seeded) or pretrain (the "
                          "flow-pretrain stage's FlowNet, e.g. distilled from DIS; same models widths)",
                          choices=FLOWNET_INITS),
    "init_checkpoint": Param(None, (str, type(None)), "a train checkpoint.pt whose network weights start a fresh "
                             "run (not its optimisers or epoch; e.g. Cityscapes -> KITTI); its sha256 is keyed, "
                             "not its path", keyed=False),
}


def _inputs(params: Mapping[str, Any], manifest: Manifest) -> dict[str, str]:
    masked = params["method"] == "paper" or params.get("mask_dynamic")
    roles = {"shards": "shard", "masks": "segment"} if masked else {"shards": "shard"}
    if params["flownet_init"] == "pretrain":
        roles["flownet"] = "flow-pretrain"
    return roles


def _validate(params: Mapping[str, Any], manifest: Manifest) -> None:
    from jdof_pipe.models import ModelConfig

    ModelConfig.from_dict(params["models"], where=manifest.where("stages", "train", "params", "models"))
    if params["flownet_init"] == "pretrain" and params["init_checkpoint"]:
        raise UserError(f"{manifest.where('stages', 'train', 'params')}: flownet_init: pretrain and "
                        "init_checkpoint both set the FlowNet's weights; keep one")
    rigid = refresh_is_rigid(params["refresh_mode"], manifest)
    if params["refresh_flow"] == "dis" and not rigid:
        raise UserError(f"{manifest.where('stages', 'train', 'params', 'refresh_flow')}: refresh_flow: dis needs "
                        "refresh_mode: rigid (DIS alone would remake the initial masks)")
    if params["refresh_backward"] and not rigid:
        raise UserError(f"{manifest.where('stages', 'train', 'params', 'refresh_backward')}: refresh_backward: true "
                        "needs refresh_mode: rigid (the flows t -> t-1 serve the rigid test)")


def _key_extra(params: Mapping[str, Any], manifest: Manifest) -> dict[str, Any]:
    margin = params.get("flow_automask")
    extra: dict[str, Any] = {} if margin is None else {"flow_automask": float(margin)}
    if params.get("refresh_flow", "flownet") != "flownet":
        extra["refresh_flow"] = params["refresh_flow"]
    if params.get("refresh_backward"):
        extra["refresh_backward"] = True
    extra.update(_refresh_extra(params, manifest))
    if not params.get("init_checkpoint"):
        return extra
    from jdof_pipe.cache.keys import sha256_file
    from jdof_pipe.train.init_weights import init_path

    return {**extra, "init_checkpoint_sha256": sha256_file(init_path(params["init_checkpoint"], manifest))}


def _refresh_extra(params: Mapping[str, Any], manifest: Manifest) -> dict[str, Any]:
    """How the stages key the mask refresh's segment entries (the manifest's segment params with
    ``refresh_mode`` on top): a new segment-stage version or rule, or a changed segment param, then
    retrains (the refresh's masks are part of the training). Empty for a run that never refreshes."""
    uses_masks = params.get("method", "paper") == "paper" or params.get("mask_dynamic")
    if not (uses_masks and params.get("refresh_every")):
        return {}
    from jdof_pipe.cache.keys import cache_key
    from jdof_pipe.resolve import key_extra, resolve_params
    from stages.segment import STAGE as SEGMENT

    seg = {**resolve_params(SEGMENT, manifest), **({"mode": params["refresh_mode"]} if params.get("refresh_mode") else {})}
    return {"refresh_segment": cache_key(SEGMENT.name, SEGMENT.version, SEGMENT.keyed_params(seg), {},
                                         key_extra(SEGMENT, seg, manifest))}


def _run_part(ctx: Context, part: str, writer: PartWriter) -> None:
    from jdof_pipe.train.loop import train

    train(ctx, writer)


def _finalize(ctx: Context, writer: PartWriter) -> None:
    from jdof_pipe.train.loop import cleanup_work

    cleanup_work(ctx)


STAGE = Stage(
    name="train", version="5", doc="joint DepthNet/PoseNet/FlowNet training with periodic mask refresh (DDP)",
    params=PARAMS, outputs=["checkpoint.pt", "flownet.pt", "metrics.csv", "curves.png", "summary.json"],
    parts=lambda ctx: ["model"], run_part=_run_part, finalize=_finalize, inputs=_inputs, validate=_validate,
    key_extra=_key_extra,
    resources=Resources(cpus=8, gpus=1, mem="32G", time="24:00:00"), sharded=False, distributed=True,
    seeded=True,
)
