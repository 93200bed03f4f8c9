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

import shutil
import sys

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
from jdof_pipe.train.sample_log import SampleLog
from jdof_pipe.train.tensorboard_log import log_refresh_images, wanted
from jdof_pipe.train.reader import make_loader, make_stream, steps_in_epoch
from jdof_pipe.train.flow_target import FlowTarget
from jdof_pipe.train.refresh import open_segment, refresh_masks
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


class _Run:
    """One training run's pieces, set up in this order: :meth:`setup` (nets, optimisers, a fresh
    start or a resume), :meth:`epochs` (refresh, stream, step, checkpoint), :meth:`finish` (the
    final probe and the outputs, rank 0)."""

    def __init__(self, ctx: Context, cfg: TrainConfig, env: DistEnv, flag: preempt.PreemptFlag) -> None:
        self.ctx, self.cfg, self.env, self.flag = ctx, cfg, env, flag
        self.seed = ctx.seed + cfg.seed_offset
        if self.seed < 0:
            raise UserError(f"manifest seed + stages.train.params.seed_offset must be >= 0, got {self.seed}")
        self.work = work_dir(ctx)
        self.shards = ctx.inputs["shards"]
        self.masks_in = ctx.inputs.get("masks") if cfg.uses_masks else None
        self.target = FlowTarget.of(cfg, self.masks_in)
        self.stream: Any = None
        self.log: MetricsLog | None = None

    def setup(self) -> None:
        cfg, env = self.cfg, self.env
        self.work.mkdir(parents=True, exist_ok=True)
        preempt.clear_marker(self.work, env.is_main)
        if env.device.type == "cpu":
            keep_freed_memory()  # no page-fault storm from re-mmapping the big per-step tensors
        seed_all(self.seed)  # the same initial weights on every rank
        self.nets = place(JointNets(cfg.models), env)
        if cfg.compile:
            for net in (self.nets.depth, self.nets.pose, self.nets.flow):
                net.compile()  # in place: parameter names, so checkpoints, stay the same
        self.optims, self.scheds = build_optimizers(self.nets, cfg)
        remote = self.ctx.entry.remote
        if remote is not None and not (self.work / WORK_NAME).is_file():  # requeued on another machine
            remote.fetch_file(self.ctx.entry, f"work/{WORK_NAME}")
        payload = load_work(self.work)
        if payload is None:
            _init_weights(self.ctx, self.nets)
        self.ema = maybe_average(self.nets, cfg.ema_decay)  # starts from the initial weights
        if payload is None:
            self.state = TrainState(mask_key=self.masks_in.key if self.masks_in is not None else None)
            seed_all(self.seed + 1000003 * env.rank)  # per-rank random streams from here on
        else:
            self._resume(payload)
        self.tnets = wrap(self.nets, env)
        events = self.work / "tb" if wanted(cfg.tensorboard, "stages.train.params") else None
        self.log = (MetricsLog(self.work / "metrics.csv", keep=self.state.metrics_rows, tensorboard=events)
                    if env.is_main else None)
        self.segment = None
        if self.masks_in is not None:
            self.segment = (self.masks_in if self.state.mask_key == self.masks_in.key
                            else open_segment(self.ctx.manifest, self.state.mask_key or ""))
        self.cached_flow = self.target.at(self.segment)
        self.probe = (probe_batches(self.shards, self.seed, cfg, env, self.masks_in, self.target.first())
                      if env.is_main else [])
        if payload is None and self.probe:
            self.state.probe_initial = probe_terms(self.nets, self.probe, cfg, env)  # before the first step
            if self.log is not None and self.log.tb is not None:
                self.log.tb.scalars(self.state.probe_initial, 0, prefix="probe/")
        self.handed_on = self.ema.nets if self.ema is not None else self.nets  # refreshes, probe, outputs

    def _resume(self, payload: dict[str, Any]) -> None:
        self.state = restore(payload, self.nets, self.optims, self.scheds, self.work / WORK_NAME, self.ema)
        saved = len(payload["rng"])
        if saved != self.env.world_size and self.env.is_main:  # elastic: the reader deals the rest afresh
            print(f"train: resuming a checkpoint of {saved} rank(s) on {self.env.world_size}: the rest of "
                  f"epoch {self.state.epoch} is dealt to {self.env.world_size} rank(s) in the same global order",
                  file=sys.stderr, flush=True)
        if self.env.rank < saved:
            restore_rng(payload["rng"][self.env.rank])
        else:  # a rank the checkpoint did not have: its own stream, as at a fresh start
            seed_all(self.seed + 1000003 * self.env.rank + self.state.step)

    def checkpoint(self) -> None:
        state = self.state
        state.reader = self.stream.state_dict(consumed=state.consumed) if state.consumed else None
        rng = gather_objects(self.env, capture_rng())
        if self.log is not None:
            self.log.sync()
            state.metrics_rows = self.log.rows
            save_work(self.work, train_payload(self.nets, self.optims, self.scheds, state, rng, self.cfg, self.ema))
            if self.ctx.entry.remote is not None:  # a remote cache: the resume point survives this machine
                self.ctx.entry.remote.push_file(self.ctx.entry, f"work/{WORK_NAME}")
        barrier(self.env)

    def stop_if_preempted(self, save: bool = True) -> None:
        """Every rank, at a step boundary: if any rank got the signal, checkpoint (unless the state
        on disk is already this one) and exit."""
        if not self.flag.agreed(self.env):
            return
        if save:
            self.checkpoint()
        text = preempt.message(self.flag, self.state.epoch, self.state.step, self.work / WORK_NAME)
        preempt.announce(text, self.work, self.env.is_main)
        barrier(self.env)
        raise preempt.Preempted(text)

    def _refresh(self, epoch: int) -> None:
        flow, self.segment = refresh_masks(self.ctx.manifest, self.shards, self.handed_on.flow, self.cfg.models,
                                           epoch, self.work, self.env, self.ctx.registry,
                                           mode=self.cfg.refresh_mode, nets=self.handed_on,
                                           flow=self.cfg.refresh_flow, backward=self.cfg.refresh_backward)
        self.state.mask_key, self.state.refreshed_for = self.segment.key, epoch
        self.cached_flow = self.target.after_refresh(self.cached_flow, flow)
        if self.log is not None and self.log.tb is not None and self.probe:
            log_refresh_images(self.log.tb, self.handed_on, self.probe[0], self.segment, self.cfg, self.env,
                               self.state.step)
        for pair in (["flow", flow.key], ["segment", self.segment.key]):
            if pair not in self.state.produces:
                self.state.produces.append(pair)
        self.stop_if_preempted()

    def epochs(self) -> None:
        cfg, state = self.cfg, self.state
        samples = SampleLog(self.work / "samples.csv", self.env, state.step) if cfg.sample_log else None
        trainer = Trainer(cfg, self.env, self.tnets, self.optims, state, self.log, self.checkpoint,
                          self.stop_if_preempted, self.ema, samples)
        try:
            for epoch in range(state.epoch, cfg.epochs):
                self.stop_if_preempted(save=state.consumed == 0)  # mid-epoch: just resumed from that checkpoint
                if cfg.refreshes_at(epoch) and state.refreshed_for < epoch:
                    self._refresh(epoch)
                state.mask_history[str(epoch)] = state.mask_key or "-"
                self.stream = make_stream(self.shards, self.seed, epoch, cfg.batch_size, self.env, self.segment,
                                          state.reader, self.cached_flow)
                state.consumed = self.stream.start  # 0 after an elastic resume: the rest was dealt afresh
                loader = make_loader(self.stream, cfg.batch_size, cfg.num_workers, self.env)
                run_epoch(trainer, loader, steps_in_epoch(self.stream, cfg.batch_size, cfg.max_steps_per_epoch),
                          len(self.stream))
                step_schedulers(self.scheds)
                state.start_epoch(epoch + 1)
                self.checkpoint()
        finally:
            if self.log is not None:
                self.log.sync()

    def finish(self, writer: PartWriter) -> dict[str, Any] | None:
        if not self.env.is_main:
            return None
        rng = [capture_rng()]
        probed = {"samples": sum(len(b["key"]) for b in self.probe),
                  "mask_entry": self.masks_in.key if self.masks_in is not None else None,
                  "initial": self.state.probe_initial,
                  "final": probe_terms(self.handed_on, self.probe, self.cfg, self.env)} if self.probe else None
        if probed is not None and self.log is not None and self.log.tb is not None:
            self.log.tb.scalars(probed["final"], self.state.step, prefix="probe/")
        if self.log is not None:
            self.log.close()  # the events are complete before write_outputs copies them
        payload = final_payload(train_payload(self.nets, self.optims, self.scheds, self.state, rng, self.cfg, self.ema))
        return write_outputs(writer, payload, self.handed_on, self.state, self.cfg, self.work, probed)


def _train(ctx: Context, writer: PartWriter, cfg: TrainConfig, env: DistEnv,
           flag: preempt.PreemptFlag) -> dict[str, Any] | None:
    run = _Run(ctx, cfg, env, flag)
    run.setup()
    try:
        run.epochs()
        return run.finish(writer)
    finally:
        if run.log is not None:
            run.log.close()


def cleanup_work(ctx: Context) -> None:
    """After the entry is complete: drop the resume checkpoint (the outputs hold the final state)."""
    (work_dir(ctx) / WORK_NAME).unlink(missing_ok=True)
    shutil.rmtree(work_dir(ctx) / "tb", ignore_errors=True)  # the entry's tb/ holds the events now
    if ctx.entry.remote is not None:
        ctx.entry.remote.remove_file(ctx.entry, f"work/{WORK_NAME}")
    preempt.clear_marker(work_dir(ctx), True)
