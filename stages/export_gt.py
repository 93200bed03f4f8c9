"""Stage ``export-gt``: ground-truth depth of an evaluation split, per protocol, as npz parts.

Inputs:    ``dataset`` -> the ``synth`` stage's entry when the dataset's format is ``synth``;
           otherwise the dataset root on disk (its path and the split file's sha256 enter the key).
Params:    ``protocol`` (``eigen``: velodyne GT through ``generate_depth_map(vel_depth=True)`` at the
           camera's full size; ``benchmark`` / ``annotated``: the annotated depth PNGs;
           ``depth_selection``: KITTI depth-selection ``subset``), ``dataset``, ``split``,
           ``gt_dataset`` (a ``kitti_depth`` dataset holding the annotated PNGs; null = the dataset's
           own root, as in the synthetic world), ``masks``, ``frames_per_part``, ``on_missing``.
Outputs:   ``gt/<part>.npz``        {sample key: (H, W) float32 depth in metres, 0 = no GT}
           ``masks/<part>.npz``     {sample key: (H, W) bool moving-object pixels} (synthetic world:
                                    ``gt/obj`` ids whose ``objects.json`` entry is moving)
           ``index/<part>.parquet``, ``index.parquet``  a row per frame: key, part, drive, frame, side,
                                    image and GT paths, GT size, valid and dynamic pixel counts
           ``summary.json``         protocol, frame count, skipped frames and why
Resources: 1 cpu per part (velodyne projection is ~10 ms a frame).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any, Mapping

from jdof_pipe.errors import UserError
from jdof_pipe.manifest.model import DatasetSpec, Manifest
from jdof_pipe.stage import Context, Param, PartWriter, Resources, Stage

PARAMS = {
    "protocol": Param("eigen", str, "which GT: velodyne (eigen), annotated PNGs (benchmark = annotated) "
                      "or KITTI depth selection", choices=("eigen", "benchmark", "annotated", "depth_selection")),
    "dataset": Param("synthetic", str, "a datasets: name (synth or kitti_raw; kitti_depth_selection for "
                     "depth_selection)"),
    "split": Param("demo/test_files.txt", str, "a splits: name, or for synth a split file under the world's "
                   "splits/ (not used by depth_selection)"),
    "gt_dataset": Param(None, (str, type(None)), "benchmark / annotated: a kitti_depth dataset with the "
                        "annotated PNGs (null: the dataset's own root)"),
    "subset": Param("val_selection_cropped", str, "depth_selection: the subset folder"),
    "masks": Param(True, bool, "export moving-object masks where the dataset has object ids"),
    "frames_per_part": Param(100, int, "frames per npz part", minimum=1),
    "on_missing": Param("error", str, "a frame without image or GT: exit 2 naming it, or skip and list it",
                        choices=("error", "skip")),
}
ROOT_FORMATS = {"eigen": ("synth", "kitti_raw"), "benchmark": ("synth", "kitti_raw"),
                "annotated": ("synth", "kitti_raw"), "depth_selection": ("kitti_depth_selection",)}


def _spec(manifest: Manifest, name: str, where: str) -> DatasetSpec:
    if name not in manifest.datasets:
        known = ", ".join(manifest.datasets) or "none"
        raise UserError(f"{where}: dataset {name!r} is not defined under datasets: (defined: {known})")
    return manifest.datasets[name]


def _where(manifest: Manifest, key: str) -> str:
    return f"{manifest.where('stages', 'export-gt', 'params', key)}: stages.export-gt.params.{key}"


def _inputs(params: Mapping[str, Any], manifest: Manifest) -> dict[str, str]:
    spec = manifest.datasets.get(params["dataset"])
    return {"dataset": "synth"} if spec is not None and spec.format == "synth" else {}


def _validate(params: Mapping[str, Any], manifest: Manifest) -> None:
    spec = _spec(manifest, params["dataset"], _where(manifest, "dataset"))
    allowed = ROOT_FORMATS[params["protocol"]]
    if spec.format not in allowed:
        raise UserError(f"{_where(manifest, 'dataset')}: protocol {params['protocol']} needs a dataset of format "
                        f"{' or '.join(allowed)}; {params['dataset']!r} is {spec.format}")
    if params["gt_dataset"] is not None:
        gt = _spec(manifest, params["gt_dataset"], _where(manifest, "gt_dataset"))
        if gt.format != "kitti_depth":
            raise UserError(f"{_where(manifest, 'gt_dataset')}: expected a kitti_depth dataset, "
                            f"{params['gt_dataset']!r} is {gt.format}")


def _key_extra(params: Mapping[str, Any], manifest: Manifest) -> dict[str, Any]:
    _validate(params, manifest)  # also when the stage is only pulled in upstream (not listed, not validated)
    spec = manifest.datasets[params["dataset"]]
    extra: dict[str, Any] = {"format": spec.format, "root": spec.location}
    if params["gt_dataset"] is not None:
        extra["gt_root"] = manifest.datasets[params["gt_dataset"]].location
    if params["split"] in manifest.splits and params["protocol"] != "depth_selection":
        extra["split_sha256"] = hashlib.sha256(manifest.splits[params["split"]].read_bytes()).hexdigest()
    return extra


def _root(ctx: Context) -> Path:
    """The dataset's root: the synth entry, else the manifest's folder (index paths are relative to it)."""
    from jdof_pipe.data.remote_dataset import split_root

    spec = _spec(ctx.manifest, ctx.params["dataset"], "export-gt")
    if "dataset" in ctx.inputs:
        return Path(ctx.inputs["dataset"].path)
    return split_root(spec, ctx.manifest.splits.get(ctx.params["split"]))


def _frames(ctx: Context):
    from jdof_pipe.data.sources import split_file
    from jdof_pipe.data.splits import parse_split_file
    from jdof_pipe.data.remote_dataset import local_root
    from jdof_pipe.evaluation.gt_frames import kitti_gt_frames, selection_gt_frames

    p = ctx.params
    root = _root(ctx)
    spec = _spec(ctx.manifest, p["dataset"], "export-gt")
    if p["protocol"] == "depth_selection":
        frames, skipped = selection_gt_frames(root, p["subset"])
    else:
        gt_root = local_root(ctx.manifest.datasets[p["gt_dataset"]]) if p["gt_dataset"] else None
        entries = parse_split_file(split_file(ctx.manifest, spec, p["split"], root))
        frames, skipped = kitti_gt_frames(p["protocol"], root, entries, gt_root)
    if skipped and p["on_missing"] == "error":
        raise UserError(f"export-gt: sample {skipped[0].key}: {skipped[0].reason} ({len(skipped)} frame(s) "
                        "affected; on_missing: skip leaves them out)")
    if not frames:
        raise UserError(f"export-gt: dataset {p['dataset']!r} split {p['split']!r}: no frame with GT")
    return frames, skipped


def _parts(ctx: Context) -> list[str]:
    frames, _ = _frames(ctx)
    n = -(-len(frames) // ctx.params["frames_per_part"])
    return [f"{i:06d}" for i in range(n)]


def _run_part(ctx: Context, part: str, w: PartWriter) -> None:
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from jdof_pipe.data.dataset_paths import relative_source
    from jdof_pipe.evaluation.gt_entry import INDEX_SCHEMA
    from jdof_pipe.evaluation.gt_load import load_dynamic_mask, load_gt_depth
    from jdof_pipe.npzio import save_npz

    p = ctx.params
    frames, _ = _frames(ctx)
    root = _root(ctx)
    n = p["frames_per_part"]
    depths, masks, rows = {}, {}, []
    for f in frames[int(part) * n:(int(part) + 1) * n]:
        depth = load_gt_depth(f, p["protocol"]).astype(np.float32)
        mask = load_dynamic_mask(f, depth.shape) if p["masks"] else None
        depths[f.key] = depth
        if mask is not None:
            masks[f.key] = mask
        rows.append({"key": f.key, "part": part, "drive": f.drive, "frame": f.frame, "side": f.side,
                     "image": relative_source(f.image, root), "source": relative_source(f.source, root), "height": depth.shape[0], "width": depth.shape[1],
                     "n_valid": int((depth > 0).sum()), "has_mask": mask is not None,
                     "n_dynamic": int((mask & (depth > 0)).sum()) if mask is not None else 0})
    save_npz(w.path(f"gt/{part}.npz"), depths)
    if masks:
        save_npz(w.path(f"masks/{part}.npz"), masks)
    pq.write_table(pa.Table.from_pylist(rows, schema=INDEX_SCHEMA), w.path(f"index/{part}.parquet"))


def _finalize(ctx: Context, w: PartWriter) -> None:
    import pyarrow.parquet as pq

    from jdof_pipe.parquetio import concat_parts

    table = concat_parts(ctx.entry, "index")
    pq.write_table(table, w.path("index.parquet"))
    _, skipped = _frames(ctx)
    p = ctx.params
    summary = {"protocol": p["protocol"], "dataset": p["dataset"],
               "split": p["subset"] if p["protocol"] == "depth_selection" else p["split"],
               "frames": table.num_rows, "frames_with_mask": sum(table.column("has_mask").to_pylist()),
               "valid_pixels": sum(table.column("n_valid").to_pylist()),
               "skipped": [dataclasses.asdict(s) for s in skipped]}
    w.path("summary.json").write_text(json.dumps(summary, indent=1) + "\n")


STAGE = Stage(
    name="export-gt", version="2", doc="ground-truth depth of an evaluation split (eigen velodyne, annotated, "
    "depth selection) with moving-object masks",
    params=PARAMS, outputs=["gt/*.npz", "masks/*.npz", "index/*.parquet", "index.parquet", "summary.json"],
    parts=_parts, run_part=_run_part, finalize=_finalize, inputs=_inputs, key_extra=_key_extra,
    validate=_validate, resources=Resources(cpus=1, mem="2G", time="00:30:00"),
)
