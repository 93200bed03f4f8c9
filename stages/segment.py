"""Stage ``segment``: flow -> motion-segmentation label maps and a per-region Parquet table.

Inputs:    ``flow`` -> the ``flow`` stage's entry.
Params:    ``mode`` (``paper``: the paper's edge-based segmentation; ``residual``: remove the dominant
           ego-motion first; ``hybrid``: both), ``min_area`` (px at 352x1216, scaled with the image area), ``threshold``.
Outputs:   ``labels/<part>.npz``    one (H, W) uint8 label map per sample key: 0 = primary (static)
                                    region, 1..k dynamic regions, largest first
           ``regions/<part>.parquet`` and ``regions.parquet``: a row per region (key, shard, region,
                                    area, bbox, mean flow, fraction, flow entry key, params hash)
Resources: 1 cpu per part.
"""

from __future__ import annotations

import hashlib
import json

from jdof_pipe.stage import Context, Param, PartWriter, Resources, Stage

PARAMS = {
    "mode": Param("paper", str, "segmentation mode (hybrid: paper regions plus residual-motion regions)",
                  choices=("paper", "residual", "hybrid")),
    "min_area": Param(3000, int, "minimum region area in px at 352x1216 (scaled with the image area)", minimum=0),
    "threshold": Param(0.5, float, "flow-gradient threshold in px/px (3x3 Sobel / 8)", minimum=0),
}


def _params_hash(params: dict) -> str:
    return hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest()[:16]


def _parts(ctx: Context) -> list[str]:
    return list(ctx.inputs["flow"].parts())


def _run_part(ctx: Context, part: str, w: PartWriter) -> None:
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from jdof_pipe.npzio import load_npz, save_npz
    from jdof_pipe.segmentation import region_stats, segment_motion

    p = ctx.params
    flow_entry = ctx.inputs["flow"]
    flows = load_npz(flow_entry.file(f"flow/{part}.npz"))
    labels, rows = {}, []
    for key in sorted(flows):
        flow = flows[key].astype(np.float32)
        lab = segment_motion(flow, mode=p["mode"], min_area=p["min_area"], threshold=p["threshold"])
        labels[key] = lab.astype(np.uint8)
        for r in region_stats(lab, flow):
            rows.append({"key": key, "shard": part, **r, "flow_entry": flow_entry.key, "params_hash": _params_hash(p)})
    save_npz(w.path(f"labels/{part}.npz"), labels)
    pq.write_table(pa.Table.from_pylist(rows), w.path(f"regions/{part}.parquet"))


def _finalize(ctx: Context, w: PartWriter) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    tables = [pq.read_table(ctx.entry.file(f"regions/{p}.parquet")) for p in ctx.entry.parts()]
    table = pa.concat_tables(tables)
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
        "mean_dynamic_regions": sum(counts) / max(1, len(counts)), "mode": ctx.params["mode"]}, indent=1) + "\n")


STAGE = Stage(
    name="segment", version="2", doc="optical-flow-based motion segmentation into label maps + regions.parquet",
    params=PARAMS, outputs=["labels/*.npz", "regions.parquet", "summary.json"], parts=_parts, run_part=_run_part,
    finalize=_finalize, inputs={"flow": "flow"}, resources=Resources(cpus=1, mem="4G", time="01:00:00"),
)
