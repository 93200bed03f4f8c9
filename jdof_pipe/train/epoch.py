"""One epoch of optimiser steps: timing, logging, progress bar, step-cadence checkpoints and the
preemption check (:mod:`jdof_pipe.train.preempt`) at each step boundary."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Iterable

from jdof_pipe.progress import progress
from jdof_pipe.train.batch import to_device
from jdof_pipe.train.config import TrainConfig
from jdof_pipe.train.ddp import DistEnv, autocast, mean_over_ranks
from jdof_pipe.train.ema import WeightAverage
from jdof_pipe.train.metrics_log import MetricsLog
from jdof_pipe.train.nets import TrainNets
from jdof_pipe.train.optim import learning_rates
from jdof_pipe.train.sample_log import SampleLog
from jdof_pipe.train.state import TrainState
from jdof_pipe.train.step import train_step


def _never_preempted() -> None:
    pass


@dataclass
class Trainer:
    """What every step needs. ``checkpoint()`` saves a work checkpoint at the current state (a
    collective under DDP: every rank calls it at the same step); ``stop_if_preempted()``, called
    by every rank after each step but an epoch's last, checkpoints and raises ``Preempted`` when any
    rank got the preemption signal. ``ema``: the weight average updated after every step;
    ``samples``: the sample log (train param ``sample_log``)."""

    cfg: TrainConfig
    env: DistEnv
    nets: TrainNets
    optims: dict
    state: TrainState
    log: MetricsLog | None
    checkpoint: Callable[[], None]
    stop_if_preempted: Callable[[], None] = _never_preempted
    ema: WeightAverage | None = None
    samples: SampleLog | None = None


def run_epoch(tr: Trainer, batches: Iterable[dict], total_steps: int, num_samples: int) -> list[dict]:
    """Train ``state.epoch`` from ``state.consumed`` up to ``total_steps`` steps; returns the rows
    logged (every rank computes them; rank 0 writes them). ``num_samples``: the rank's epoch size."""
    cfg, env, st = tr.cfg, tr.env, tr.state
    done = st.consumed // cfg.batch_size
    bar = progress(total_steps, f"train epoch {st.epoch}", "step", initial=done, show=env.is_main, leave=False)
    rows: list[dict] = []
    it = iter(batches)
    tr.nets.train()
    try:
        for k in range(done, total_steps):
            t0 = time.perf_counter()
            try:
                raw = next(it)
            except StopIteration:
                break
            batch = to_device(raw, env.device, env.channels_last)
            t1 = time.perf_counter()
            terms = train_step(tr.nets, tr.optims, batch, cfg, autocast(env), st.epoch + k / max(1, total_steps),
                               step=st.step)
            if tr.ema is not None:
                tr.ema.update(tr.nets.raw)
            t2 = time.perf_counter()
            st.step += 1
            st.consumed = min(num_samples, (k + 1) * cfg.batch_size)
            if tr.samples is not None:
                tr.samples.record(st.epoch, st.step, raw["key"], raw["padded"].tolist())
            wait, total = t1 - t0, t2 - t0
            terms.update(samples_per_s=batch.size * env.world_size / max(total, 1e-9),
                         data_wait=wait / max(total, 1e-9))
            terms = mean_over_ranks(env, terms)
            row = {"epoch": st.epoch, "step": st.step, **terms, **learning_rates(tr.optims),
                   "mask_entry": st.mask_key or "-"}
            rows.append(row)
            if tr.log is not None:
                tr.log.append(row)
            bar.set_postfix(ph=f"{terms['ph']:.4f}", flow=f"{terms['flow_net']:.3f}", refresh=False)
            bar.update(1)
            if k + 1 < total_steps:
                tr.stop_if_preempted()  # a collective under DDP: every rank, every step
            if cfg.checkpoint_every and st.step % cfg.checkpoint_every == 0 and k + 1 < total_steps:
                tr.checkpoint()
    finally:
        bar.close()
    return rows
