"""Stage ``evaluate-flow``: a trained FlowNet on the KITTI Flow 2015 layout -> per-sample Parquet + summary.

Inputs:    ``model`` -> the ``train`` stage's entry; ``dataset`` -> the ``synth`` entry when the dataset's
           format is ``synth`` (its ``flow2015/`` folder); otherwise a ``kitti_flow2015`` dataset root.
Params:    ``dataset``, ``split`` (``training``), ``flow_dir`` / ``noc_dir`` (GT folders), ``width`` /
           ``height`` (null: the training size), ``scale`` (FlowNet output used, 0 = finest),
           ``untrained`` (also the untrained FlowNet), ``dis`` (also the OpenCV DIS baseline: a preset or
           null), ``samples_per_part``, ``samples`` (pictures for the report), ``batch_size``, ``device``.
Method:    both frames resized to the working size, FlowNet t -> t+1, the flow resized back to the
           GT size with its vectors scaled (``resize_flow``); EPE and Fl-all (outlier: EPE > 3 px and
           > 5 % of |GT|) on occ and noc; Fl-bg / Fl-fg split by obj_map. Fl pools pixels over all
           samples, EPE is the mean of per-sample EPEs (:func:`jdof_pipe.metrics.pool_flow_errors`).
Outputs:   ``frames/<part>.parquet``, ``frames.parquet``  a row per sample, model and mask (occ / noc)
           ``samples/<key>.npz``  image, pred, gt, valid, epe map (NaN = no GT), obj_map (if any)
           ``summary.json``       per model and mask: pooled figures; samples without GT flow skipped
Resources: 1 cpu per part.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from jdof_pipe.errors import UserError
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.stage import Context, Param, PartWriter, Resources, Stage

PARAMS = {
    "dataset": Param("synthetic", str, "a datasets: name of format kitti_flow2015 (or synth: its flow2015/)"),
    "split": Param("training", str, "the Flow 2015 split folder"),
    "flow_dir": Param("flow_occ", str, "GT flow folder of all pixels (occ)"),
    "noc_dir": Param("flow_noc", str, "GT flow folder of non-occluded pixels (skipped if absent)"),
    "width": Param(None, (int, type(None)), "working width (null: the training size)", minimum=16),
    "height": Param(None, (int, type(None)), "working height (null: the training size)", minimum=16),
    "scale": Param(0, int, "FlowNet output scale (0 = finest)", minimum=0),
    "untrained": Param(False, bool, "also evaluate the untrained FlowNet (same config and init seed)"),
    "dis": Param(None, (str, type(None)), "also evaluate OpenCV DIS with this preset (null = no)",
                 choices=(None, "ultrafast", "fast", "medium")),
    "samples_per_part": Param(50, int, "samples per part", minimum=1),
    "samples": Param(4, int, "samples whose pictures are saved for the report", minimum=0),
    "batch_size": Param(8, int, "pairs per forward pass", minimum=1, keyed=False),
    "device": Param("auto", str, "auto (cuda when available), cpu, cuda or cuda:N", keyed=False),
}
FORMATS = ("synth", "kitti_flow2015")


def _where(manifest: Manifest, key: str) -> str:
    return f"{manifest.where('stages', 'evaluate-flow', 'params', key)}: stages.evaluate-flow.params.{key}"


def _inputs(params: Mapping[str, Any], manifest: Manifest) -> dict[str, str]:
    spec = manifest.datasets.get(params["dataset"])
    roles = {"model": "train"}
    if spec is not None and spec.format == "synth":
        roles["dataset"] = "synth"
    return roles


def _validate(params: Mapping[str, Any], manifest: Manifest) -> None:
    spec = manifest.datasets.get(params["dataset"])
    if spec is None:
        raise UserError(f"{_where(manifest, 'dataset')}: dataset {params['dataset']!r} is not defined under datasets:")
    if spec.format not in FORMATS:
        raise UserError(f"{_where(manifest, 'dataset')}: expected a dataset of format kitti_flow2015 or synth, "
                        f"{params['dataset']!r} is {spec.format}")


def _key_extra(params: Mapping[str, Any], manifest: Manifest) -> dict[str, Any]:
    _validate(params, manifest)  # also when the stage is only pulled in upstream (not listed, not validated)
    spec = manifest.datasets[params["dataset"]]
    return {"root": spec.location}


def _samples(ctx: Context):
    from jdof_pipe.data.kitti import list_flow2015_samples

    p = ctx.params
    spec = ctx.manifest.datasets[p["dataset"]]
    if "dataset" in ctx.inputs:
        root = Path(ctx.inputs["dataset"].path) / "flow2015"
    else:
        from jdof_pipe.data.remote_dataset import local_root

        root = local_root(spec)
    all_samples = list_flow2015_samples(root, p["split"], p["flow_dir"], p["noc_dir"])
    with_gt = [s for s in all_samples if s.flow is not None]
    if not with_gt:
        raise UserError(f"{root / p['split'] / p['flow_dir']}: no GT flow for any of {len(all_samples)} samples")
    return with_gt, [s.key for s in all_samples if s.flow is None]


def _parts(ctx: Context) -> list[str]:
    samples, _ = _samples(ctx)
    return [f"{i:06d}" for i in range(-(-len(samples) // ctx.params["samples_per_part"]))]


def _save_sample(w: PartWriter, key: str, image, pred, gt) -> None:
    from jdof_pipe.evaluation.flow_rows import epe_map
    from jdof_pipe.npzio import save_npz

    flow, valid = gt.occ
    arrays = {"image": image, "pred": pred, "gt": flow, "valid": valid, "epe": epe_map(pred, flow, valid)}
    if gt.obj_map is not None:
        arrays["obj_map"] = gt.obj_map
    save_npz(w.path(f"samples/{key}.npz"), arrays)


def _run_part(ctx: Context, part: str, w: PartWriter) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq
    from tqdm import tqdm

    from jdof_pipe.data.frames import read_rgb
    from jdof_pipe.evaluation import models
    from jdof_pipe.evaluation.flow_rows import FLOW_ROW_SCHEMA, load_flow_gt, sample_rows
    from jdof_pipe.evaluation.trained import trained_model

    p = ctx.params
    samples, _ = _samples(ctx)
    sample_keys = {s.key for s in samples[:p["samples"]]}
    n = p["samples_per_part"]
    mine = samples[int(part) * n:(int(part) + 1) * n]
    model = trained_model(ctx.inputs["model"], ctx.seed, p["width"], p["height"])
    predictors = models.flow_predictors(model, p["device"], p["untrained"], p["dis"], p["scale"])
    rows = []
    bs = p["batch_size"]
    for i in tqdm(range(0, len(mine), bs), desc=f"evaluate-flow {part}", unit="batch", leave=False, disable=None):
        chunk = mine[i:i + bs]
        pairs = [(read_rgb(s.image1, s.key), read_rgb(s.image2, s.key)) for s in chunk]
        gts = [load_flow_gt(s) for s in chunk]
        for name, predict in predictors.items():
            for s, pair, gt, pred in zip(chunk, pairs, gts, predict(pairs)):
                rows += sample_rows(s.key, name, pred, gt)
                if name == "trained" and s.key in sample_keys:
                    _save_sample(w, s.key, pair[0], pred, gt)
    pq.write_table(pa.Table.from_pylist(rows, schema=FLOW_ROW_SCHEMA), w.path(f"frames/{part}.parquet"))


def _finalize(ctx: Context, w: PartWriter) -> None:
    import pyarrow.parquet as pq

    from jdof_pipe.parquetio import concat_parts

    from jdof_pipe.evaluation.summary import flow_summary

    table = concat_parts(ctx.entry, "frames")
    pq.write_table(table, w.path("frames.parquet"))
    samples, no_gt = _samples(ctx)
    p = ctx.params
    summary = {"dataset": p["dataset"], "split": p["split"], "samples": len(samples), "skipped_no_gt": no_gt,
               "model_entry": ctx.inputs["model"].key, "models": flow_summary(table.to_pylist()),
               "sample_keys": [s.key for s in samples[:p["samples"]]]}
    w.path("summary.json").write_text(json.dumps(summary, indent=1) + "\n")


STAGE = Stage(
    name="evaluate-flow", version="1", doc="KITTI Flow 2015 EPE / Fl-all (occ, noc, bg, fg) of a trained FlowNet",
    params=PARAMS, outputs=["frames/*.parquet", "frames.parquet", "samples/*.npz", "summary.json"],
    parts=_parts, run_part=_run_part, finalize=_finalize, inputs=_inputs, key_extra=_key_extra,
    validate=_validate, resources=Resources(cpus=1, mem="4G", time="01:00:00"), seeded=True,
)
