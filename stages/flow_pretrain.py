"""Stage ``flow-pretrain``: a FlowNet warm-up on the shards (optional cold start of masks and training).

Inputs:    ``shards`` -> the ``shard`` stage's entry (frames t and t+1 of every triplet); with
           ``objective: distill`` also ``flow`` -> the ``flow`` stage's entry (the target, e.g. DIS).
Params:    ``PARAMS``: the objective, the FlowNet widths (``models``: a ModelConfig preset or mapping;
           its ``flow`` widths and ``num_scales`` are used), epochs, batch size, Adam lr, smoothness
           weight, ``max_steps``, the occlusion-mask schedule, ``seed_offset``; ``device`` and
           ``workers`` are not keyed. Loss: ``photometric`` (self-supervised): occlusion-masked L_pe
           (alpha 0.45) both ways + edge-aware smoothness over the multi-scale outputs
           (``jdof_pipe.flow.pretrain_loss``); ``distill``: the multi-scale EPE against the cached
           flow (``jdof_pipe.flow.distill``). A ``distill`` warm-up cannot feed the ``flow`` stage
           it learns from (``source: pretrain`` would be a stage cycle, refused).
Outputs:   ``flownet.pt``   a ``kind: flownet`` checkpoint (``jdof_pipe.checkpoint.save_flownet``) that
                            the ``flow`` stage reads with ``source: checkpoint``
           ``metrics.csv``  one row per optimiser step (``jdof_pipe.flow.objectives.metrics``)
           ``summary.json`` steps, samples, per-epoch mean loss terms, the final mean flow
           ``tb/``          TensorBoard events of the loss terms (when tensorboard imports)
Parts:     one (``pretrain``). Under torchrun every rank trains its share of the samples (DDP,
           gloo on CPU / nccl on GPU) and rank 0 commits the files.
Seeding:   the seed is the manifest seed + ``seed_offset``; it fixes the FlowNet's initial weights
           and the sample order, so a CPU run is reproducible bit for bit.
"""

from __future__ import annotations

import csv
import io
import json
import math
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

from jdof_pipe.errors import UserError
from jdof_pipe.flow.objectives import OBJECTIVES, TERMS, metrics
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.stage import Context, Param, PartWriter, Resources, Stage
from jdof_pipe.train.tensorboard_log import TensorBoardLog, merge_events, wanted

if TYPE_CHECKING:  # pragma: no cover
    from jdof_pipe.models import ModelConfig

PARAMS = {
    "objective": Param("photometric", str, "photometric (self-supervised: L_pe + smoothness) or distill (regress "
                       "the flow stage's flow, e.g. DIS: a FlowNet near the real flow in a few CPU minutes)",
                       choices=OBJECTIVES),
    "models": Param("demo", (str, dict), "ModelConfig preset name or mapping (the flow widths and "
                    "num_scales are used)"),
    "epochs": Param(20, int, "passes over the shards", minimum=1),
    "batch_size": Param(4, int, "frame pairs per step (per rank)", minimum=1),
    "lr": Param(1e-3, float, "Adam learning rate (constant)", minimum=0.0),
    "smoothness": Param(0.1, float, "weight of the edge-aware flow smoothness", minimum=0.0),
    "max_steps": Param(None, (int, type(None)), "stop after this many steps (null: run every epoch)", minimum=1),
    "occlusion_from": Param(0, int, "step from which the forward-backward occlusion mask applies", minimum=0),
    "max_occluded": Param(0.5, float, "an image whose mask exceeds this fraction is left unmasked",
                          minimum=0.0),
    "seed_offset": Param(0, int, "added to the manifest seed (initial weights and sample order)", minimum=0),
    "device": Param("auto", str, "cpu, cuda, cuda:N or auto (cuda when available)", keyed=False),
    "workers": Param(0, int, "DataLoader worker processes", minimum=0, keyed=False),
    "amp": Param(True, bool, "bf16 autocast and channels_last on GPU (ignored on CPU)", keyed=False),
    "compile": Param(False, bool, "torch.compile the FlowNet (first steps compile: minutes)", keyed=False),
    "tensorboard": Param("auto", str, "TensorBoard events of the loss terms in tb/ (auto: when the tensorboard "
                         "package imports)", choices=("auto", "on", "off"), keyed=False),
}
PART = "pretrain"


def _inputs(params: Mapping[str, Any], manifest: Manifest) -> dict[str, str]:
    if params["objective"] == "distill":
        return {"shards": "shard", "flow": "flow"}
    return {"shards": "shard"}


def _model_config(params: Mapping[str, Any], manifest: Manifest) -> "ModelConfig":
    from jdof_pipe.models import ModelConfig

    where = manifest.where("stages", "flow-pretrain", "params", "models")
    return ModelConfig.from_dict(params["models"], where=f"{where}: models")


def _validate(params: Mapping[str, Any], manifest: Manifest) -> None:
    _model_config(params, manifest)
    if params["lr"] <= 0:
        raise UserError(f"{manifest.where('stages', 'flow-pretrain', 'params', 'lr')}: lr must be > 0")
    if params["max_occluded"] > 1:
        raise UserError(f"{manifest.where('stages', 'flow-pretrain', 'params', 'max_occluded')}: "
                        "max_occluded is a fraction, at most 1")


def _run_part(ctx: Context, part: str, w: PartWriter) -> None:
    from jdof_pipe.train.ddp import init_distributed, shutdown

    where = ctx.manifest.where("stages", "flow-pretrain", "params", "device")
    env = init_distributed(ctx.params["device"], amp=ctx.params["amp"],
                           where=f"{where}: stages.flow-pretrain.params.device")
    try:
        _train(ctx, w, env)
    finally:
        shutdown(env)


def _train(ctx: Context, w: PartWriter, env: Any) -> None:
    import torch
    import torch.distributed as dist

    from jdof_pipe.progress import progress

    from jdof_pipe.checkpoint import save_flownet
    from jdof_pipe.data.shard_entry import shard_list
    from jdof_pipe.flow.pretrain import PretrainConfig, pretrain_flownet, shard_pairs
    from jdof_pipe.train.reader import flow_lookup
    from jdof_pipe.models import FlowNet
    from jdof_pipe.speed import autocast_for, prepare

    p = ctx.params
    cfg = _model_config(p, ctx.manifest)
    seed = int(ctx.seed) + int(p["seed_offset"])
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        net = FlowNet(cfg.flow.widths, cfg.num_scales)
    device = env.device
    channels_last = env.amp  # the GPU layout with autocast; the CPU keeps the layout its results were measured in
    prepare(net, device, channels_last=channels_last, compile=p["compile"])
    model: torch.nn.Module = net
    if dist.is_initialized() and dist.get_world_size() > 1:
        model = torch.nn.parallel.DistributedDataParallel(net, device_ids=[device] if device.type == "cuda" else None)
    rows = shard_list(ctx.inputs["shards"])
    paths, counts = [r["path"] for r in rows], [int(r["count"]) for r in rows]
    config = PretrainConfig(epochs=p["epochs"], lr=float(p["lr"]), smoothness=float(p["smoothness"]),
                            max_steps=p["max_steps"], occlusion_from=p["occlusion_from"],
                            max_occluded=float(p["max_occluded"]), objective=p["objective"])
    target = flow_lookup(ctx.inputs["flow"]) if config.objective == "distill" else None
    world = dist.get_world_size() if dist.is_initialized() else 1
    total = config.epochs * math.ceil(math.ceil(sum(counts) / world) / p["batch_size"])  # pad policy
    total = min(total, config.max_steps or total)
    events = tempfile.TemporaryDirectory(prefix="jdof-tb-")
    main = not dist.is_initialized() or dist.get_rank() == 0
    tb = TensorBoardLog(Path(events.name)) if main and wanted(p["tensorboard"], "stages.flow-pretrain.params") else None
    with progress(total, "flow-pretrain", "step", leave=False) as bar:
        def log(row: dict[str, Any]) -> None:
            bar.update(1)
            if tb is not None:
                tb.scalars(row, bar.n, prefix="flow-pretrain/")
            extra = {"epe": f"{row['epe']:.3f}"} if "epe" in row else {"occ": f"{row['occluded']:.2f}"}
            bar.set_postfix(loss=f"{row['loss']:.4f}", **extra, refresh=False)

        def batches(epoch: int) -> Any:
            return shard_pairs(paths, counts, p["batch_size"], seed, epoch, p["workers"], flow=target)

        history = pretrain_flownet(model, batches, config, device, log, autocast_for(device, env.amp), channels_last)
    if not history:
        raise UserError(f"stage flow-pretrain: the shards of {ctx.inputs['shards'].path} gave no training batch")
    info = {"stage": "flow-pretrain", "objective": config.objective, "shards_key": ctx.inputs["shards"].key,
            "seed": seed, "steps": len(history)}
    if target is not None:
        info["flow_key"] = ctx.inputs["flow"].key
    save_flownet(w.path("flownet.pt"), net, cfg, info=info)
    w.path("metrics.csv").write_text(_csv(history, config.objective))
    if tb is not None:  # the events beside metrics.csv: <entry>/tb/
        tb.close()
        merge_events(Path(events.name), w)
    events.cleanup()
    w.path("summary.json").write_text(json.dumps(_summary(history, info, device.type), indent=1) + "\n")


def _csv(history: list[dict[str, Any]], objective: str) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(metrics(objective)), lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()} for row in history)
    return buf.getvalue()


def _summary(history: list[dict[str, Any]], info: dict[str, Any], device: str) -> dict[str, Any]:
    epochs = []
    for e in sorted({r["epoch"] for r in history}):
        rows = [r for r in history if r["epoch"] == e]
        means = {k: sum(r[k] for r in rows) / len(rows) for k in TERMS[info["objective"]]}
        epochs.append({"epoch": e, "steps": len(rows), **means})
    last = history[-1]
    return {**info, "samples": last["samples"], "device": device, "epochs": epochs,
            "first_loss": history[0]["loss"], "last_loss": last["loss"],
            "last_mean_flow_px": [last["mean_u"], last["mean_v"]]}


STAGE = Stage(
    name="flow-pretrain", version="4", doc=__doc__.splitlines()[0].split(": ", 1)[1],
    params=PARAMS, outputs=["flownet.pt", "metrics.csv", "summary.json"], parts=lambda ctx: [PART],
    run_part=_run_part, inputs=_inputs, validate=_validate, sharded=False, distributed=True, seeded=True,
    resources=Resources(cpus=4, gpus=1, mem="16G", time="04:00:00"),
)
