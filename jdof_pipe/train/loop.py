"""The training run the ``train`` stage executes: epochs, refresh cadence, checkpoint cadence.

Order of one epoch e: refresh the masks if ``refresh_every`` says so (from the FlowNet as it is
after epoch e-1), record which mask entry epoch e reads, stream its samples (resuming mid-epoch
from the checkpoint's reader state), step; at the end step the lr schedulers and save an
epoch-end checkpoint. Under torchrun every rank runs this; rank 0 writes checkpoints and logs.
SIGUSR2 (preemption) is caught for the whole run: at the next step boundary (after a step, at an
epoch start, after a refresh) the ranks agree, checkpoint and exit 75 (:mod:`.preempt`). A fresh
run with ``init_checkpoint`` starts from that file's network weights (:mod:`.init_weights`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from jdof_pipe.errors import UserError
from jdof_pipe.models import JointNets
from jdof_pipe.stage import Context, PartWriter
from jdof_pipe.train import preempt
from jdof_pipe.train.checkpointing import WORK_NAME, final_payload, load_work, restore, save_work, train_payload
from jdof_pipe.train.config import TrainConfig
from jdof_pipe.train.ddp import DistEnv, barrier, gather_objects, init_distributed, place, shutdown, wrap
from jdof_pipe.train.ema import maybe_average
from jdof_pipe.train.epoch import Trainer, run_epoch
from jdof_pipe.train.init_weights import init_path, load_init_flownet, load_init_weights
from jdof_pipe.train.malloc import keep_freed_memory
from jdof_pipe.train.metrics_log import MetricsLog
from jdof_pipe.train.optim import build_optimizers, step_schedulers
from jdof_pipe.train.outputs import write_outputs
from jdof_pipe.train.probe import probe_batches, probe_terms
from jdof_pipe.train.reader import make_loader, make_stream, steps_in_epoch
from jdof_pipe.train.refresh import flow_of, open_segment, refresh_masks
from jdof_pipe.train.rng import capture_rng, restore_rng, seed_all
from jdof_pipe.train.state import TrainState


def work_dir(ctx: Context) -> Path:
    """``<entry>/work``: survives a killed attempt (unlike the part's staging folder)."""
    return ctx.entry.path / "work"


def train(ctx: Context, writer: PartWriter) -> dict[str, Any] | None:
    """Run (or resume) the whole training; rank 0 writes the outputs and returns the summary."""
    cfg = TrainConfig.from_params(ctx.params)
    with preempt.catching() as flag:
        env = init_distributed(cfg.device, cfg.amp)
        try:
            return _train(ctx, writer, cfg, env, flag)
        finally:
            shutdown(env)


def _init_weights(ctx: Context, nets: JointNets) -> None:
    """``init_checkpoint`` (a fresh run only): the file the entry's key hashed; ``flownet_init:
    pretrain``: the FlowNet of the ``flow-pretrain`` input entry."""
    if ctx.params.get("init_checkpoint"):
        expect = (ctx.entry.meta() or {}).get("extra", {}).get("init_checkpoint_sha256")
        load_init_weights(nets, init_path(ctx.params["init_checkpoint"], ctx.manifest), expect)
    if ctx.params.get("flownet_init") == "pretrain":
        load_init_flownet(nets, ctx.inputs["flownet"].file("flownet.pt"))


def _train(ctx: Context, writer: PartWriter, cfg: TrainConfig, env: DistEnv,
           flag: preempt.PreemptFlag) -> dict[str, Any] | None:
    seed = ctx.seed + cfg.seed_offset
    if seed < 0:
        raise UserError(f"manifest seed + stages.train.params.seed_offset must be >= 0, got {seed}")
    work = work_dir(ctx)
    work.mkdir(parents=True, exist_ok=True)
    preempt.clear_marker(work, env.is_main)
    if env.device.type == "cpu":
        keep_freed_memory()  # no page-fault storm from re-mmapping the big per-step tensors
    seed_all(seed)  # the same initial weights on every rank
    nets = place(JointNets(cfg.models), env)
    optims, scheds = build_optimizers(nets, cfg)
    masks_in = ctx.inputs.get("masks") if cfg.uses_masks else None
    state = TrainState(mask_key=masks_in.key if masks_in is not None else None)
    payload = load_work(work)
    if payload is None:
        _init_weights(ctx, nets)
    ema = maybe_average(nets, cfg.ema_decay)  # starts from the initial weights
    if payload is not None:
        state = restore(payload, nets, optims, scheds, work / WORK_NAME, ema)
        if len(payload["rng"]) != env.world_size:
            raise UserError(f"{work / WORK_NAME}: saved by {len(payload['rng'])} ranks, this run has "
                            f"{env.world_size}; resume with the same number of processes")
        restore_rng(payload["rng"][env.rank])
    else:
        seed_all(seed + 1000003 * env.rank)  # per-rank random streams from here on
    tnets = wrap(nets, env)
    log = MetricsLog(work / "metrics.csv", keep=state.metrics_rows, tensorboard=work / "tb") if env.is_main else None
    segment = None
    if masks_in is not None:
        segment = masks_in if state.mask_key == masks_in.key else open_segment(ctx.manifest, state.mask_key or "")
    behind = masks_in if cfg.flow_target == "initial" else segment     # a resumed run's target too
    cached_flow = flow_of(behind) if cfg.uses_cached_flow and behind is not None else None
    shards = ctx.inputs["shards"]
    current: dict[str, Any] = {}
    first_flow = flow_of(masks_in) if cfg.uses_cached_flow and masks_in is not None else None
    probe = probe_batches(shards, seed, cfg, env, masks_in, first_flow) if env.is_main else []
    if payload is None and probe:
        state.probe_initial = probe_terms(nets, probe, cfg, env)  # before the first step

    def checkpoint() -> None:
        state.reader = current["stream"].state_dict(consumed=state.consumed) if state.consumed else None
        rng = gather_objects(env, capture_rng())
        if log is not None:
            log.sync()
            state.metrics_rows = log.rows
            save_work(work, train_payload(nets, optims, scheds, state, rng, cfg, ema))
        barrier(env)

    def stop_if_preempted(save: bool = True) -> None:
        """Every rank, at a step boundary: if any rank got the signal, checkpoint (unless the state
        on disk is already this one) and exit."""
        if not flag.agreed(env):
            return
        if save:
            checkpoint()
        text = preempt.message(flag, state.epoch, state.step, work / WORK_NAME)
        preempt.announce(text, work, env.is_main)
        barrier(env)
        raise preempt.Preempted(text)

    trainer = Trainer(cfg, env, tnets, optims, state, log, checkpoint, stop_if_preempted, ema)
    handed_on = ema.nets if ema is not None else nets  # what refreshes, the probe and the outputs use
    try:
        for epoch in range(state.epoch, cfg.epochs):
            stop_if_preempted(save=state.consumed == 0)  # mid-epoch: just resumed from that checkpoint
            if cfg.refreshes_at(epoch) and state.refreshed_for < epoch:
                flow, segment = refresh_masks(ctx.manifest, shards, handed_on.flow, cfg.models, epoch, work, env,
                                              ctx.extra.get("registry"), mode=cfg.refresh_mode, nets=handed_on)
                state.mask_key, state.refreshed_for = segment.key, epoch
                if cfg.flow_target == "cached":
                    cached_flow = flow
                for pair in (["flow", flow.key], ["segment", segment.key]):
                    if pair not in state.produces:
                        state.produces.append(pair)
                stop_if_preempted()
            state.mask_history[str(epoch)] = state.mask_key or "-"
            stream = make_stream(shards, seed, epoch, cfg.batch_size, env, segment, state.reader, cached_flow)
            current["stream"] = stream
            loader = make_loader(stream, cfg.batch_size, cfg.num_workers, env)
            run_epoch(trainer, loader, steps_in_epoch(stream, cfg.batch_size, cfg.max_steps_per_epoch),
                      len(stream))
            step_schedulers(scheds)
            state.start_epoch(epoch + 1)
            checkpoint()
    finally:
        if log is not None:
            log.close()
    if not env.is_main:
        return None
    rng = [capture_rng()]
    probed = {"samples": sum(len(b["key"]) for b in probe),
              "mask_entry": masks_in.key if masks_in is not None else None,
              "initial": state.probe_initial, "final": probe_terms(handed_on, probe, cfg, env)} if probe else None
    payload = final_payload(train_payload(nets, optims, scheds, state, rng, cfg, ema))
    return write_outputs(writer, payload, handed_on, state, cfg, work, probed)


def cleanup_work(ctx: Context) -> None:
    """After the entry is complete: drop the resume checkpoint (the outputs hold the final state)."""
    (work_dir(ctx) / WORK_NAME).unlink(missing_ok=True)
    preempt.clear_marker(work_dir(ctx), True)
