"""Stage ``segment``: flow -> motion-segmentation label maps and a per-region Parquet table.

Inputs:    ``flow`` -> the ``flow`` stage's entry; through its recorded ``shards`` input also the
           shard entry (each sample's own K, :func:`jdof_pipe.cache.lineage.upstream_entry`) and,
           when that shard entry's dataset is the ``synth`` stage's world, the world's exact GT.
Params:    ``mode`` (``paper``: the paper's edge-based segmentation; ``residual``: remove the dominant
           ego-motion first, with the sample's K at the flow's resolution; ``hybrid``: both;
           ``contact``: the paper's regions where the flow, read as a static point under the
           fitted ego-motion, floats above the ground or sinks below it
           (:mod:`jdof_pipe.segmentation.contact`); ``rigid``: where the flow disagrees with the flow entry's ``rigid`` arrays, the rigid
           flow of a checkpoint's depth and pose, :mod:`jdof_pipe.segmentation.rigid` (where the flow
           entry also has the flows t -> t-1, flow params ``backward: true``, a pixel whose rigid
           flow or flow leaves the image is tested against t-1; in ``contact`` mode a point beyond the ground
           stays moving only where the flow t -> t-1 agrees); ``oracle``:
           the synthetic world's exact masks, no flow read, :mod:`jdof_pipe.segmentation.oracle`),
           ``min_area`` (px at 352x1216, scaled with the image area), ``threshold``, for
           ``rigid`` mode ``rigid_px`` and ``rigid_ratio`` (keyed only in that mode), for ``contact``
           mode ``unconfirmed`` (``ignore``: the paper's regions the contact test drops are in no
           region, label 255, and training leaves them out; keyed only when not ``static``).
Outputs:   ``labels/<part>.npz``    one (H, W) uint8 label map per sample key: 0 = primary (static)
                                    region, 1..k dynamic regions, largest first, 255 = no region
           ``labels_t1/<part>.npz`` frame t+1's labels: the label map forward-warped by the flow
                                    (:mod:`jdof_pipe.segmentation.warp_labels`)
           ``regions/<part>.parquet`` and ``regions.parquet``: a row per region (key, shard, region,
                                    area, bbox, mean flow, fraction, flow entry key, params hash)
           ``quality/<part>.json``  mask-quality pixel counts against the synthetic world's GT
                                    (:mod:`jdof_pipe.segmentation.quality`), or why there are none
           ``summary.json``         counts of regions, ``ignored_fraction`` (pixels in no region), ``quality``: recall / precision, also
                                    ``capped`` to each sample's k largest regions (what a training
                                    with ``max_regions: k`` uses); null, with ``quality_reason``, on
                                    data without GT
Resources: 1 cpu per part.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any, Mapping

from jdof_pipe.manifest.model import Manifest
from jdof_pipe.segmentation.rigid import PX, RATIO
from jdof_pipe.segmentation.segment import MODES, UNCONFIRMED
from jdof_pipe.stage import Context, Param, PartWriter, Resources, Stage

RIGID_PARAMS = ("rigid_px", "rigid_ratio")
ORACLE = "oracle"  # not a segment_motion mode: the labels come from the world's GT, not the flow
PARAMS = {
    "mode": Param("paper", str, "segmentation mode (hybrid: paper regions plus residual-motion regions; contact: "
                  "paper regions where the flow puts a point off the ground; rigid: flow vs the flow entry's "
                  "rigid flow of depth + pose; oracle: the synthetic world's exact masks of what visibly moves, "
                  "an upper bound for experiments)", choices=(*MODES, ORACLE)),
    "min_area": Param(3000, int, "minimum region area in px at 352x1216 (scaled with the image area)", minimum=0),
    "threshold": Param(0.5, float, "flow-gradient threshold in px/px (3x3 Sobel / 8)", minimum=0),
    # keyed through _key_extra in rigid mode only: the other modes' entries keep their keys
    "rigid_px": Param(PX, float, "rigid mode: a pixel moves when its flow is more than this many px from the "
                      "rigid flow (px at 1216 px width, scaled with the image width: 1.5 px at 416) and more than "
                      "rigid_ratio times the rigid flow's length", minimum=0, keyed=False),
    "rigid_ratio": Param(RATIO, float, "rigid mode: the flow's distance from the rigid flow must also exceed this "
                         "fraction of the rigid flow's length (unitless)", minimum=0, keyed=False),
    "unconfirmed": Param("static", str, "contact mode only: the paper's regions the contact test drops join the static "
                         "region (static) or are in no region, label 255, left out of training's losses (ignore)",
                         choices=UNCONFIRMED, keyed=False),
}


def _unconfirmed(params: Mapping[str, Any]) -> str:
    """What ``unconfirmed`` does here: its value in contact mode, ``static`` (no effect) in the others."""
    return params["unconfirmed"] if params["mode"] == "contact" else "static"


def _key_extra(params: Mapping[str, Any], manifest: Manifest) -> dict[str, Any]:
    # contact and rigid mode changed what they make of the flows t -> t-1 (a flow entry with backward:
    # true): the same inputs may now give other labels, so their entries got new keys
    if params["mode"] == "contact":  # unconfirmed keyed when it is not the default (older keys stand)
        return {"contact_version": 2, **({} if _unconfirmed(params) == "static" else
                                         {"unconfirmed": _unconfirmed(params)})}
    return {**{k: params[k] for k in RIGID_PARAMS}, "rigid_version": 2} if params["mode"] == "rigid" else {}


def _params_hash(params: dict) -> str:
    """A short hash of the params that shape the labels (the rigid ones in rigid mode only)."""
    used = {k: v for k, v in params.items() if (params["mode"] == "rigid" or k not in RIGID_PARAMS)
            and (k != "unconfirmed" or _unconfirmed(params) != "static")}
    return hashlib.sha256(json.dumps(used, sort_keys=True).encode()).hexdigest()[:16]


def _parts(ctx: Context) -> list[str]:
    return list(ctx.inputs["flow"].parts())


def _run_part(ctx: Context, part: str, w: PartWriter) -> None:
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from jdof_pipe.cache.lineage import upstream_entry
    from jdof_pipe.data.shard_entry import intrinsics_at, part_intrinsics, stored_size
    from jdof_pipe.errors import UserError
    from jdof_pipe.npzio import save_npz
    from jdof_pipe.segmentation import region_stats, segment_motion
    from jdof_pipe.flow.layout import load_flows
    from jdof_pipe.segmentation.layout import labels_file, quality_file, regions_file
    from jdof_pipe.segmentation.oracle import oracle_labels
    from jdof_pipe.segmentation.quality import add_counts, empty_counts, frame_counts
    from jdof_pipe.segmentation.regions import IGNORE
    from jdof_pipe.segmentation.rigid import load_back_flows, load_rigid_flows
    from jdof_pipe.segmentation.sample_gt import world_of
    from jdof_pipe.segmentation.warp_labels import warp_labels

    p = ctx.params
    flow_entry = ctx.inputs["flow"]
    shards = upstream_entry(flow_entry, "shards", "the segment stage reads each sample's K")
    samples, size = part_intrinsics(shards, part), stored_size(shards)
    world, no_gt = world_of(shards)
    flows = load_flows(flow_entry, part)
    if p["mode"] == "rigid":
        rigid_inputs = load_rigid_flows(flow_entry, part, flows)
    else:  # contact mode uses the flows t -> t-1 where the entry has them
        rigid_inputs = ({}, load_back_flows(flow_entry, part, flows) if p["mode"] == "contact" else {}, {})
    labels, labels_t1, rows = {}, {}, []
    counts, without_gt, ignored, pixels = empty_counts(), 0, 0, 0
    for key in sorted(flows):
        flow = flows[key].astype(np.float32)
        if key not in samples:
            raise UserError(f"{flow_entry.file(f'flow/{part}.npz')}: sample {key!r} is not in shard part {part} "
                            f"of {shards.path}")
        K, meta = samples[key]
        gt = world.sample(meta, flow.shape[:2]) if world is not None else None
        if p["mode"] == ORACLE:
            if gt is None:
                raise UserError(f"segment mode oracle needs the synthetic world's ground truth, and sample {key!r} "
                                f"has none ({no_gt or 'not a frame of the world'})")
            lab = oracle_labels(gt.obj, gt.motion)
        else:
            rigid, back, rigid_back = (a[key].astype(np.float32) if key in a else None for a in rigid_inputs)
            lab = segment_motion(flow, mode=p["mode"], min_area=p["min_area"], threshold=p["threshold"],
                                 K=intrinsics_at(K, size, flow.shape), rigid=rigid, rigid_px=p["rigid_px"],
                                 rigid_ratio=p["rigid_ratio"], flow_back=back, rigid_back=rigid_back,
                                 unconfirmed=_unconfirmed(p)).astype(np.uint8)
        labels[key], labels_t1[key] = lab, warp_labels(lab, flow)
        pixels += lab.size
        ignored += int((lab == IGNORE).sum())
        for r in (r for r in region_stats(lab, flow) if r["region"] != IGNORE):
            rows.append({"key": key, "shard": part, **r, "flow_entry": flow_entry.key, "params_hash": _params_hash(p)})
        if gt is not None:
            counts = add_counts(counts, frame_counts(lab, gt.obj, gt.motion))
        without_gt += world is not None and gt is None
    save_npz(w.path(labels_file(part)), labels)
    save_npz(w.path(labels_file(part, t1=True)), labels_t1)
    pq.write_table(pa.Table.from_pylist(rows), w.path(regions_file(part)))
    quality = {"counts": counts, "samples_without_gt": without_gt} if world is not None else {"reason": no_gt}
    quality.update(ignored_px=ignored, pixels=pixels)
    w.path(quality_file(part)).write_text(json.dumps(quality, sort_keys=True) + "\n")


def _finalize(ctx: Context, w: PartWriter) -> None:
    import pyarrow.parquet as pq

    from jdof_pipe.parquetio import concat_parts
    from jdof_pipe.segmentation.layout import quality_file

    from jdof_pipe.segmentation.quality import parts_summary

    quality = [json.loads(ctx.entry.file(quality_file(p)).read_text()) for p in ctx.entry.parts()]
    table = concat_parts(ctx.entry, "regions")
    pq.write_table(table, w.path("regions.parquet"))
    region = table.column("region").to_pylist()
    keys = table.column("key").to_pylist()
    dynamic: dict[str, int] = {}
    for k, r in zip(keys, region):
        dynamic[k] = dynamic.get(k, 0) + (r > 0)
    counts = list(dynamic.values())
    w.path("summary.json").write_text(json.dumps({
        "samples": len(dynamic), "regions": len(keys),
        "samples_with_dynamic_regions": sum(c > 0 for c in counts),
        "mean_dynamic_regions": sum(counts) / max(1, len(counts)), "mode": ctx.params["mode"],
        "ignored_fraction": sum(q.get("ignored_px", 0) for q in quality) / max(1, sum(q.get("pixels", 0) for q in quality)),
        **parts_summary(quality)}, indent=1) + "\n")


STAGE = Stage(
    name="segment", version="3", doc="optical-flow-based motion segmentation into label maps + regions.parquet",
    params=PARAMS, outputs=["labels/*.npz", "labels_t1/*.npz", "regions.parquet", "quality/*.json", "summary.json"],
    parts=_parts, run_part=_run_part,
    finalize=_finalize, inputs={"flow": "flow"}, key_extra=_key_extra,
    resources=Resources(cpus=1, mem="4G", time="01:00:00"),
)
