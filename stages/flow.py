"""Stage ``flow``: forward flow t -> t+1 of each triplet's centre frame, float16, one npz per shard.

Inputs:    ``shards`` -> the ``shard`` stage's entry; with ``source: pretrain`` also ``flownet`` -> the
           ``flow-pretrain`` stage's entry.
Params:    ``source`` (``dis`` needs no training; ``checkpoint`` uses a FlowNet checkpoint file, whose
           sha256 enters the cache key; ``pretrain`` the ``flow-pretrain`` stage's FlowNet),
           ``dis_preset``, ``checkpoint``, ``batch_size``, ``device``.
Outputs:   ``flow/<part>.npz``  one array per sample key, (H, W, 2) float16 pixels at the working size
           ``summary.json``     the source and the mean flow magnitude per part
Resources: 1 cpu per part for DIS; a GPU for the checkpoint source on a cluster.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Mapping

from jdof_pipe.errors import UserError
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.stage import Context, Param, PartWriter, Resources, Stage

PARAMS = {
    "source": Param("dis", str, "flow source: OpenCV DIS, a FlowNet checkpoint file, or the flow-pretrain stage",
                    choices=("dis", "checkpoint", "pretrain")),
    "dis_preset": Param("medium", str, "DIS preset", choices=("ultrafast", "fast", "medium")),
    "checkpoint": Param(None, (str, type(None)), "FlowNet checkpoint (.pt) for source: checkpoint "
                        "(its sha256 is keyed, not its path)", keyed=False),
    "batch_size": Param(8, int, "FlowNet batch size", minimum=1, keyed=False),
    "device": Param("auto", str, "cpu, cuda or auto (cuda when available)", keyed=False),
}


def _checkpoint_path(params: Mapping[str, Any], manifest: Manifest) -> Path:
    if not params["checkpoint"]:
        raise UserError(f"{manifest.where('stages', 'flow', 'params')}: source: checkpoint needs a checkpoint path")
    p = Path(params["checkpoint"]).expanduser()
    p = p if p.is_absolute() else (manifest.path.parent / p).resolve()
    if not p.is_file():
        raise UserError(f"{manifest.where('stages', 'flow', 'params', 'checkpoint')}: checkpoint not found: {p}")
    return p


def _key_extra(params: Mapping[str, Any], manifest: Manifest) -> dict[str, Any]:
    if params["source"] != "checkpoint":
        return {}
    path = _checkpoint_path(params, manifest)
    return {"checkpoint_sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


def p_is_net(params: Mapping[str, Any]) -> bool:
    return params["source"] != "dis"


def _inputs(params: Mapping[str, Any], manifest: Manifest) -> dict[str, str]:
    if params["source"] == "pretrain":
        return {"shards": "shard", "flownet": "flow-pretrain"}
    return {"shards": "shard"}


def _parts(ctx: Context) -> list[str]:
    from jdof_pipe.data.shard_entry import shard_list

    return [r["part"] for r in shard_list(ctx.inputs["shards"])]


def _run_part(ctx: Context, part: str, w: PartWriter) -> None:
    import numpy as np

    if p_is_net(ctx.params):
        import torch

        torch.set_num_threads(1)  # parts run in parallel processes: one thread each

    from jdof_pipe.data.shard_entry import iter_part_frames
    from jdof_pipe.npzio import save_npz

    p = ctx.params
    samples = iter_part_frames(ctx.inputs["shards"], part)
    if p["source"] == "dis":
        from jdof_pipe.flow.dis import DisFlow

        dis = DisFlow(p["dis_preset"])
        flows = {s["key"]: dis(s["cur"], s["next"]) for s in samples}
    else:
        from jdof_pipe.flow.checkpoint import CheckpointFlow

        path = ctx.inputs["flownet"].file("flownet.pt") if p["source"] == "pretrain" else _checkpoint_path(p, ctx.manifest)
        net = CheckpointFlow(path, p["device"])
        flows = net.flow_many(samples, p["batch_size"])
    save_npz(w.path(f"flow/{part}.npz"), {k: v.astype(np.float16) for k, v in flows.items()})
    mags = [float(np.linalg.norm(v, axis=-1).mean()) for v in flows.values()]
    w.path(f"stats/{part}.json").write_text(json.dumps({"samples": len(flows), "mean_magnitude_px":
                                                        float(np.mean(mags)) if mags else 0.0}) + "\n")


def _finalize(ctx: Context, w: PartWriter) -> None:
    stats = {p: json.loads(ctx.entry.file(f"stats/{p}.json").read_text()) for p in ctx.entry.parts()}
    source = {"dis": f"dis {ctx.params['dis_preset']}", "pretrain": f"flow-pretrain {ctx.inputs.get('flownet')}",
              "checkpoint": f"checkpoint {ctx.params['checkpoint']}"}[ctx.params["source"]]
    w.path("summary.json").write_text(json.dumps({"source": source, "parts": stats}, indent=1) + "\n")


STAGE = Stage(
    name="flow", version="2", doc="forward flow t -> t+1 of each triplet's centre frame (DIS or FlowNet)",
    params=PARAMS, outputs=["flow/*.npz", "summary.json"], parts=_parts, run_part=_run_part, finalize=_finalize,
    inputs=_inputs, key_extra=_key_extra, resources=Resources(cpus=1, mem="4G", time="01:00:00"),
)
