"""Stage ``flow``: forward flow t -> t+1 of each triplet's centre frame, float16, one npz per shard.

Inputs:    ``shards`` -> the ``shard`` stage's entry; with ``source: pretrain`` also ``flownet`` -> the
           ``flow-pretrain`` stage's entry.
Params:    ``source`` (``dis`` needs no training; ``checkpoint`` uses a FlowNet checkpoint file, whose
           sha256 enters the cache key; ``pretrain`` the ``flow-pretrain`` stage's FlowNet),
           ``dis_preset`` and the ``dis_<option>`` overrides of single DIS settings
           (:mod:`jdof_pipe.flow.dis`; null = the preset's), ``checkpoint``, ``rigid`` (with a
           ``kind: train`` checkpoint: also its DepthNet + PoseNet's rigid flow; with ``source: dis``
           the flow is DIS's and the checkpoint gives only the rigid flow), ``backward`` (also the flow t -> t-1,
           and with ``rigid: true`` the rigid flow t -> t-1), ``fb_check`` (the flow's validity mask), ``batch_size``, ``device``.
Outputs:   ``flow/<part>.npz``  one array per sample key, (H, W, 2) float16 pixels at the working size
           ``rigid/<part>.npz`` with ``rigid: true``: the same keys, the rigid flow t -> t+1 of the
                                checkpoint's depth (frame t) and pose (pair t, t+1) with the sample's K
                                (:mod:`jdof_pipe.flow.rigid`), (H, W, 2) float16 pixels
           ``back/<part>.npz``  with ``backward: true``: the flow t -> t-1 (the same source)
           ``rigid_back/<part>.npz`` with ``backward`` and ``rigid``: the rigid flow t -> t-1 (depth of
                                frame t, pose of the pair (t-1, t) inverted)
           ``valid/<part>.npz`` with ``fb_check: true``: (H, W) uint8, 1 where the flow lands in the
                                image and passes the forward-backward check (:mod:`jdof_pipe.flow.validity`)
           ``summary.json``     the source (and ``rigid: true``) and the mean flow magnitude per part
Resources: 1 cpu per part for DIS; a GPU for the checkpoint source on a cluster.
"""

from __future__ import annotations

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
    # DIS overrides (jdof_pipe.flow.dis.OPTIONS), null = the preset's value. They enter the cache key
    # through _key_extra, and only when set: a manifest that sets none keeps its flow entry's key.
    "dis_finest_scale": Param(None, (int, type(None)), "finest pyramid level DIS refines on (0 = full "
                              "resolution; medium: 1)", minimum=0, keyed=False),
    "dis_patch_size": Param(None, (int, type(None)), "DIS patch size, px (medium: 8)", minimum=1, keyed=False),
    "dis_patch_stride": Param(None, (int, type(None)), "DIS patch stride, px (medium: 3)", minimum=1, keyed=False),
    "dis_iterations": Param(None, (int, type(None)), "DIS gradient-descent iterations per patch (medium: 25)",
                            minimum=1, keyed=False),
    "dis_refine_iterations": Param(None, (int, type(None)), "DIS variational refinement iterations per level "
                                   "(medium: 5; 0 = none)", minimum=0, keyed=False),
    "dis_refine_alpha": Param(None, (float, type(None)), "DIS refinement smoothness weight (medium: 20)",
                              minimum=0, keyed=False),
    "dis_refine_gamma": Param(None, (float, type(None)), "DIS refinement gradient-constancy weight (medium: 10)",
                              minimum=0, keyed=False),
    "dis_refine_delta": Param(None, (float, type(None)), "DIS refinement colour-constancy weight (medium: 5)",
                              minimum=0, keyed=False),
    "dis_mean_normalization": Param(None, (bool, type(None)), "DIS patch mean normalisation (medium: true; "
                                    "robust to lighting changes)", keyed=False),
    "checkpoint": Param(None, (str, type(None)), "FlowNet checkpoint (.pt) for source: checkpoint, or the "
                        "kind: train checkpoint of rigid: true (its sha256 is keyed, not its path)", keyed=False),
    # keyed through _key_extra, and only when set: flow entries without rigid flows keep their keys
    "rigid": Param(False, bool, "also write rigid/<part>.npz: the rigid flow of the checkpoint's DepthNet and "
                   "PoseNet (a kind: train checkpoint; for segment mode rigid). With source: dis the flow "
                   "stays DIS's and the checkpoint gives only the rigid flow", keyed=False),
    # keyed through _key_extra, and only when set
    "backward": Param(False, bool, "also write the flow t -> t-1 (back/) and, with rigid: true, the rigid flow "
                      "t -> t-1 (rigid_back/): segment mode rigid then tests a pixel whose rigid flow or flow t -> "
                      "t+1 leaves the image against t-1, and mode contact keeps a point beyond the ground only "
                      "where t-1 agrees", keyed=False),
    # keyed through _key_extra, and only when set
    "fb_check": Param(False, bool, "also write valid/<part>.npz: 1 where the flow t -> t+1 lands in the image and "
                      "passes the forward-backward check against the flow t+1 -> t (same source); a training "
                      "whose L_flow targets this entry counts L_flow only there", keyed=False),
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


def _validate(params: Mapping[str, Any], manifest: Manifest) -> None:
    if params["rigid"] and params["source"] == "pretrain":
        raise UserError(f"{manifest.where('stages', 'flow', 'params', 'rigid')}: rigid: true needs source: "
                        "checkpoint or dis with a kind: train checkpoint (DepthNet + PoseNet), not source: pretrain")
    if params["rigid"] and not params["checkpoint"]:
        raise UserError(f"{manifest.where('stages', 'flow', 'params', 'rigid')}: rigid: true needs a kind: train "
                        "checkpoint (params checkpoint: its DepthNet + PoseNet give the rigid flow)")


def _rigid_extra(params: Mapping[str, Any], manifest: Manifest) -> dict[str, Any]:
    from jdof_pipe.cache.keys import sha256_file

    rigid = {"rigid": True} if params["rigid"] else {}
    return {"checkpoint_sha256": sha256_file(_checkpoint_path(params, manifest)), **rigid}


def _key_extra(params: Mapping[str, Any], manifest: Manifest) -> dict[str, Any]:
    _validate(params, manifest)  # also for a derived entry (the trainer's mask refresh)
    if params["source"] == "dis":
        from jdof_pipe.flow.dis import DisFlow, stage_options

        try:  # a bad value or combination fails at plan time, naming the manifest key
            DisFlow.from_params(params)
        except UserError as exc:
            raise UserError(f"{manifest.where('stages', 'flow', 'params')}: {exc}") from None
        options = stage_options(params)
        extra = {**({"dis_options": options} if options else {}),
                 **(_rigid_extra(params, manifest) if params["rigid"] else {})}
    else:
        extra = _rigid_extra(params, manifest) if params["source"] == "checkpoint" else {}
    return {**extra, **{name: True for name in ("backward", "fb_check") if params[name]}}


def p_is_net(params: Mapping[str, Any]) -> bool:
    return params["source"] != "dis"


def _inputs(params: Mapping[str, Any], manifest: Manifest) -> dict[str, str]:
    if params["source"] == "pretrain":
        return {"shards": "shard", "flownet": "flow-pretrain"}
    return {"shards": "shard"}


def _parts(ctx: Context) -> list[str]:
    from jdof_pipe.data.shard_entry import shard_list

    return [r["part"] for r in shard_list(ctx.inputs["shards"])]


def _one_thread_in_a_pool_worker() -> None:
    """A pool worker's nets run on one thread (the parts run in parallel processes). A part built in
    the calling process (``--workers 1``, a trainer's mask refresh) leaves its threads alone, also
    where this part is the first to import torch (the builder restores them only if it had)."""
    import multiprocessing

    if multiprocessing.parent_process() is not None:
        import torch

        torch.set_num_threads(1)


def _run_part(ctx: Context, part: str, w: PartWriter) -> None:
    import numpy as np

    from jdof_pipe.flow.layout import stats_file

    if p_is_net(ctx.params) or ctx.params["rigid"]:
        _one_thread_in_a_pool_worker()

    from jdof_pipe.data.shard_entry import iter_part_frames

    p = ctx.params
    samples = iter_part_frames(ctx.inputs["shards"], part)
    if p["rigid"] or p["backward"] or p["fb_check"]:  # several passes: decode the part's samples once
        samples = list(samples)
    if p["source"] == "dis":
        from jdof_pipe.flow.dis import DisFlow

        dis = DisFlow.from_params(p)

        def between(a: str, b: str) -> dict[str, Any]:
            return {s["key"]: dis(s[a], s[b]) for s in samples}
    else:
        from jdof_pipe.flow.checkpoint import CheckpointFlow

        path = ctx.inputs["flownet"].file("flownet.pt") if p["source"] == "pretrain" else _checkpoint_path(p, ctx.manifest)
        net = CheckpointFlow(path, p["device"])

        def between(a: str, b: str) -> dict[str, Any]:
            return net.flow_many(({"key": s["key"], "cur": s[a], "next": s[b]} for s in samples), p["batch_size"])
    if p["rigid"] and p["source"] != "dis":  # the FlowNet's flows and the rigid ones in one pass
        from jdof_pipe.flow.rigid import RigidFlow, flow_and_rigid

        out = flow_and_rigid(samples, net, RigidFlow(path, p["device"]), p["batch_size"], p["backward"])
        flows = out["flow"]
        _save(w, part, True, False, out["rigid"])
        if p["backward"]:
            _save(w, part, False, True, out["back"])
            _save(w, part, True, True, out["rigid_back"])
    else:
        if p["rigid"]:  # DIS's flow, the checkpoint's rigid flow
            from jdof_pipe.flow.rigid import RigidFlow

            rigid = RigidFlow(_checkpoint_path(p, ctx.manifest), p["device"])
            if p["backward"]:
                forward, back = rigid.flow_many_both(samples, p["batch_size"])
                _save(w, part, True, True, back)
            else:
                forward = rigid.flow_many(samples, p["batch_size"])
            _save(w, part, True, False, forward)
        flows = between("cur", "next")
        if p["backward"]:
            _save(w, part, False, True, between("cur", "prev"))
    _save(w, part, False, False, flows)
    if p["fb_check"]:
        _save_valid(w, part, flows, between("next", "cur"))
    mags = [float(np.linalg.norm(v, axis=-1).mean()) for v in flows.values()]
    w.path(stats_file(part)).write_text(json.dumps({"samples": len(flows), "mean_magnitude_px":
                                                    float(np.mean(mags)) if mags else 0.0}) + "\n")


def _save(w: PartWriter, part: str, rigid: bool, backward: bool, flows: Mapping[str, Any]) -> None:
    """One part's flows as float16 (:func:`jdof_pipe.flow.layout.flow_file` names the file)."""
    import numpy as np

    from jdof_pipe.flow.layout import flow_file
    from jdof_pipe.npzio import save_npz

    save_npz(w.path(flow_file(part, rigid, backward)), {k: np.asarray(v).astype(np.float16) for k, v in flows.items()})


def _save_valid(w: PartWriter, part: str, flows: Mapping[str, Any], reverse: Mapping[str, Any]) -> None:
    """One part's validity masks (:mod:`jdof_pipe.flow.validity`), (H, W) uint8."""
    from jdof_pipe.flow.layout import valid_file
    from jdof_pipe.flow.validity import flow_validity
    from jdof_pipe.npzio import save_npz

    save_npz(w.path(valid_file(part)), {k: flow_validity(v, reverse[k]) for k, v in flows.items()})


def _finalize(ctx: Context, w: PartWriter) -> None:
    from jdof_pipe.flow.dis import stage_options
    from jdof_pipe.flow.layout import stats_file

    stats = {p: json.loads(ctx.entry.file(stats_file(p)).read_text()) for p in ctx.entry.parts()}

    options = "".join(f" {k}={v}" for k, v in stage_options(ctx.params).items())
    source = {"dis": f"dis {ctx.params['dis_preset']}{options}",
              "pretrain": f"flow-pretrain {ctx.inputs.get('flownet')}",
              "checkpoint": f"checkpoint {ctx.params['checkpoint']}"}[ctx.params["source"]]
    flags = {name: True for name in ("rigid", "backward", "fb_check") if ctx.params[name]}
    w.path("summary.json").write_text(json.dumps({"source": source, **flags, "parts": stats},
                                                 indent=1) + "\n")


STAGE = Stage(
    name="flow", version="2", doc="forward flow t -> t+1 of each triplet's centre frame (DIS or FlowNet)",
    params=PARAMS, outputs=["flow/*.npz", "rigid/*.npz", "back/*.npz", "rigid_back/*.npz", "valid/*.npz", "summary.json"],
    parts=_parts, run_part=_run_part,
    finalize=_finalize, inputs=_inputs, key_extra=_key_extra, validate=_validate,
    resources=Resources(cpus=1, mem="4G", time="01:00:00"),
)
