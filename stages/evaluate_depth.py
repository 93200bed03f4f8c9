"""Stage ``evaluate-depth``: a trained DepthNet against exported GT depth -> per-frame Parquet + summary.

Inputs:    ``model`` -> the ``train`` stage's entry (``checkpoint.pt``, kind train; its shard entry
           gives the working size); ``gt`` -> the ``export-gt`` stage's entry; ``baseline`` -> the
           ``train-baseline`` stage's entry when the manifest has that stage (scored as model
           ``monodepth2``, at the same working size).
Params:    ``protocol`` (``auto``: eigen for velodyne GT, benchmark otherwise), ``min_depth``,
           ``max_depth`` (80 m by convention; the paper's text mentions 0-120 m: 120), ``garg_crop``
           (null: on for eigen), ``median_scaling``, ``width``/``height`` (null: the training size),
           ``untrained`` (also evaluate the freshly initialised nets of the same config and seed),
           ``constant`` (also score a constant depth, median-scaled: :mod:`jdof_pipe.evaluation.constant`),
           ``samples`` (frames saved for the report), ``batch_size``, ``device``.
Method:    each GT frame's image is resized to the working size (as the shard stage does), the
           finest disparity goes through ``disp_to_depth``, then the protocol of
           :mod:`jdof_pipe.metrics.protocols` at the GT size: resize, invert, valid pixels, per-image
           median scaling, clamp, the seven metrics; static / dynamic pixels where masks exist.
Outputs:   ``frames/<part>.parquet``, ``frames.parquet``  a row per frame and model (DEPTH_ROW_SCHEMA)
           ``samples/<key>.npz``  the first ``samples`` frames: image, gt, pred (scaled, clamped,
                                  at GT size), error (AbsRel map, NaN = no GT), dynamic (if any)
           ``summary.json``       protocol options, per model means (all / static / dynamic),
                                  median-scaling ratio statistics, trained-vs-untrained and
                                  trained-vs-constant comparisons
Resources: 1 cpu per part (a GPU helps for the paper-size nets).
"""

from __future__ import annotations

import json
from typing import Any, Mapping

from jdof_pipe.manifest.model import Manifest
from jdof_pipe.stage import Context, Param, PartWriter, Resources, Stage

PARAMS = {
    "protocol": Param("auto", str, "auto (eigen for velodyne GT, else benchmark), eigen or benchmark",
                      choices=("auto", "eigen", "benchmark")),
    "min_depth": Param(1e-3, float, "lower GT bound and clamp (m)", minimum=0),
    "max_depth": Param(80.0, float, "upper GT bound (eigen) and clamp (m); the paper's 0-120 m is 120",
                       minimum=0),
    "garg_crop": Param(None, (bool, type(None)), "Garg crop (null: on for eigen, off for benchmark)"),
    "median_scaling": Param(True, bool, "per-image median scaling (monocular training)"),
    "width": Param(None, (int, type(None)), "working width (null: the training size)", minimum=16),
    "height": Param(None, (int, type(None)), "working height (null: the training size)", minimum=16),
    "untrained": Param(False, bool, "also evaluate the untrained nets (same config and init seed)"),
    "constant": Param(True, bool, "also score a constant depth, median-scaled to each frame's GT median: the "
                      "floor a trained net must beat (only with median_scaling)"),
    "samples": Param(4, int, "frames whose pictures are saved for the report", minimum=0),
    "batch_size": Param(8, int, "frames per forward pass", minimum=1, keyed=False),
    "device": Param("auto", str, "auto (cuda when available), cpu, cuda or cuda:N", keyed=False),
}


BASELINE = "monodepth2"  # the model name of the train-baseline entry's rows


def _inputs(params: Mapping[str, Any], manifest: Manifest) -> dict[str, str]:
    roles = {"model": "train", "gt": "export-gt"}
    if "train-baseline" in manifest.stages:
        roles["baseline"] = "train-baseline"
    return roles


def _parts(ctx: Context) -> list[str]:
    return list(ctx.inputs["gt"].parts())


def _protocol(ctx: Context):
    from jdof_pipe.evaluation.depth_rows import depth_protocol
    from jdof_pipe.evaluation.gt_entry import gt_protocol

    p = ctx.params
    return depth_protocol(gt_protocol(ctx.inputs["gt"]), p["protocol"], p["garg_crop"], p["min_depth"],
                          p["max_depth"], p["median_scaling"])


def _sample_keys(ctx: Context) -> set[str]:
    from jdof_pipe.evaluation.gt_entry import index_rows

    return {r["key"] for r in index_rows(ctx.inputs["gt"])[:ctx.params["samples"]]}


def _save_sample(w: PartWriter, key: str, image, gt, disp, dynamic, protocol) -> None:
    import cv2
    import numpy as np

    from jdof_pipe.evaluation.depth_rows import abs_rel_map, prepared
    from jdof_pipe.npzio import save_npz

    frame = prepared(gt, disp, protocol, key)
    if image.shape[:2] != gt.shape:
        image = cv2.resize(image, (gt.shape[1], gt.shape[0]), interpolation=cv2.INTER_AREA)
    arrays = {"image": image, "gt": gt.astype(np.float32), "pred": frame.pred.astype(np.float32),
              "error": abs_rel_map(frame), "valid": frame.valid}
    if dynamic is not None:
        arrays["dynamic"] = dynamic
    save_npz(w.path(f"samples/{key}.npz"), arrays)


def _run_part(ctx: Context, part: str, w: PartWriter) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq
    from tqdm import tqdm

    from jdof_pipe.data.frames import read_rgb
    from jdof_pipe.evaluation import models
    from jdof_pipe.evaluation.constant import ConstantDepth
    from jdof_pipe.evaluation.depth_rows import DEPTH_ROW_SCHEMA, frame_row
    from jdof_pipe.evaluation.gt_entry import index_rows, load_part, with_image_paths
    from jdof_pipe.evaluation.trained import trained_model

    p = ctx.params
    gt_entry = ctx.inputs["gt"]
    model = trained_model(ctx.inputs["model"], ctx.seed, p["width"], p["height"])
    predictors = models.depth_predictors(model, p["device"], p["untrained"])
    if "baseline" in ctx.inputs:
        base = trained_model(ctx.inputs["baseline"], ctx.seed, *model.size)
        predictors[BASELINE] = models.depth_predictors(base, p["device"])["trained"]
    protocol = _protocol(ctx)
    if p["constant"] and protocol.median_scaling:
        predictors["constant"] = ConstantDepth(model.size)
    sample_keys = _sample_keys(ctx)
    index = with_image_paths(gt_entry, index_rows(gt_entry, part))
    depths, masks = load_part(gt_entry, part)
    rows = []
    bs = p["batch_size"]
    for i in tqdm(range(0, len(index), bs), desc=f"evaluate-depth {part}", unit="batch", leave=False, disable=None):
        chunk = index[i:i + bs]
        images = [read_rgb(r["image"], r["key"]) for r in chunk]
        for name, predict in predictors.items():
            for r, img, disp in zip(chunk, images, predict(images)):
                key = r["key"]
                rows.append(frame_row(key, name, depths[key], disp, masks.get(key), protocol))
                if name == "trained" and key in sample_keys:
                    _save_sample(w, key, img, depths[key], disp, masks.get(key), protocol)
    pq.write_table(pa.Table.from_pylist(rows, schema=DEPTH_ROW_SCHEMA), w.path(f"frames/{part}.parquet"))


def _finalize(ctx: Context, w: PartWriter) -> None:
    import dataclasses

    import pyarrow.parquet as pq

    from jdof_pipe.parquetio import concat_parts

    from jdof_pipe.evaluation.gt_entry import gt_protocol, index_rows
    from jdof_pipe.evaluation.summary import comparisons, depth_summary

    table = concat_parts(ctx.entry, "frames")
    pq.write_table(table, w.path("frames.parquet"))
    models = depth_summary(table.to_pylist())
    gt = ctx.inputs["gt"]
    sample_keys = [r["key"] for r in index_rows(gt)[:ctx.params["samples"]]]
    summary = {"protocol": dataclasses.asdict(_protocol(ctx)), "gt_protocol": gt_protocol(gt),
               "gt_entry": gt.key, "model_entry": ctx.inputs["model"].key,
               "frames": models["trained"]["frames"], "models": models, "samples": sample_keys}
    summary.update(comparisons(models))
    w.path("summary.json").write_text(json.dumps(summary, indent=1) + "\n")


STAGE = Stage(
    name="evaluate-depth", version="3", doc="depth metrics of a trained DepthNet on exported GT (Eigen / benchmark)",
    params=PARAMS, outputs=["frames/*.parquet", "frames.parquet", "samples/*.npz", "summary.json"],
    parts=_parts, run_part=_run_part, finalize=_finalize, inputs=_inputs,
    resources=Resources(cpus=1, mem="4G", time="01:00:00"), seeded=True,
)
