"""Stage ``shard``: a dataset + split -> ``triplets.parquet`` and webdataset tar shards of triplets.

Inputs:    ``dataset`` -> the ``synth`` stage's entry when the dataset's format is ``synth``;
           otherwise the dataset root on disk (its path enters the key) and the split file (its sha256).
Params:    see ``PARAMS`` (working size, stride, image format and quality, samples per shard, bad frames).
Outputs:   ``shards/<part>.tar``   per sample ``<key>.prev.jpg, .cur.jpg, .next.jpg, .K.npy, .meta.json``
           ``index/<part>.parquet`` the part's triplet rows
           ``triplets.parquet``    every triplet (key, dataset, drive, frame, side, frame paths relative
                                   to the dataset root, K, shard)
           ``shards.json``         ``[{path, count, keys}]`` (the streaming reader needs the counts)
           ``summary.json``        counts, triplets skipped for missing neighbours, bad frames skipped
Resources: 1 cpu per part (JPEG encode); parts run in a process pool locally, as array tasks on SLURM.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any, Mapping

from jdof_pipe.errors import UserError
from jdof_pipe.manifest.model import Manifest
from jdof_pipe.stage import Context, Param, PartWriter, Resources, Stage

PARAMS = {
    "dataset": Param("synthetic", str, "name of a dataset under datasets: (format synth, kitti_raw or cityscapes)"),
    "split": Param("demo/train_files.txt", str,
                   "a splits: name, or for synth a split file under the world's splits/; for cityscapes the split folder"),
    "width": Param(416, int, "working width (px)", minimum=16),
    "height": Param(128, int, "working height (px)", minimum=16),
    "stride": Param(1, int, "frame offset of t-1 / t+1", minimum=1),
    "image_format": Param("jpg", str, "image encoding inside the tar", choices=("jpg", "png")),
    "jpeg_quality": Param(95, int, "JPEG quality (1-100)", minimum=1),
    "samples_per_shard": Param(None, (int, type(None)), "triplets per tar (null: from shard_size_mb)", minimum=1),
    "shard_size_mb": Param(150.0, float, "target tar size when samples_per_shard is null", minimum=1),
    "on_bad_frame": Param("error", str, "a missing/corrupt frame: exit 2 naming it, or skip and list it",
                          choices=("error", "skip")),
}


def _inputs(params: Mapping[str, Any], manifest: Manifest) -> dict[str, str]:
    spec = manifest.datasets.get(params["dataset"])
    return {"dataset": "synth"} if spec is not None and spec.format == "synth" else {}


def _key_extra(params: Mapping[str, Any], manifest: Manifest) -> dict[str, Any]:
    from jdof_pipe.data.sources import dataset_spec

    spec = dataset_spec(manifest, params["dataset"])
    extra: dict[str, Any] = {"format": spec.format, "root": spec.location}
    if params["split"] in manifest.splits:
        extra["split_sha256"] = hashlib.sha256(manifest.splits[params["split"]].read_bytes()).hexdigest()
    return extra


def _validate(params: Mapping[str, Any], manifest: Manifest) -> None:
    from jdof_pipe.data.sources import dataset_spec

    dataset_spec(manifest, params["dataset"])
    if params["jpeg_quality"] > 100:
        raise UserError(f"{manifest.where('stages', 'shard', 'params', 'jpeg_quality')}: jpeg_quality must be <= 100")


def _root(ctx: Context) -> Path:
    """The dataset's root: the synth entry, else the manifest's folder (the index's frame paths are
    relative to it, so the entry does not depend on where the cache lives)."""
    from jdof_pipe.data.sources import dataset_spec

    from jdof_pipe.data.remote_dataset import split_root

    spec = dataset_spec(ctx.manifest, ctx.params["dataset"])
    if "dataset" in ctx.inputs:
        return Path(ctx.inputs["dataset"].path)
    return split_root(spec, ctx.manifest.splits.get(ctx.params["split"]))


def _triplets(ctx: Context):
    from jdof_pipe.data.sources import dataset_spec, enumerate_triplets

    p = ctx.params
    spec = dataset_spec(ctx.manifest, p["dataset"])
    root = _root(ctx)
    triplets, skipped = enumerate_triplets(ctx.manifest, spec, Path(root), p["split"], p["width"], p["height"],
                                           p["stride"])
    if not triplets:
        raise UserError(f"dataset {p['dataset']!r} split {p['split']!r}: no triplets "
                        f"({len(skipped)} entries skipped, e.g. {skipped[0].reason if skipped else 'empty split'})")
    return [dataclasses.replace(t, dataset=p["dataset"]) for t in triplets], skipped


def _per_shard(params: Mapping[str, Any]) -> int:
    if params["samples_per_shard"]:
        return int(params["samples_per_shard"])
    bpp = 0.35 if params["image_format"] == "jpg" else 2.0  # rough encoded bytes per pixel per channel
    per_sample = 3 * params["width"] * params["height"] * 3 * bpp
    return max(1, int(params["shard_size_mb"] * 1e6 // per_sample))


def _parts(ctx: Context) -> list[str]:
    triplets, _ = _triplets(ctx)
    n = -(-len(triplets) // _per_shard(ctx.params))
    return [f"{i:06d}" for i in range(n)]


def _run_part(ctx: Context, part: str, w: PartWriter) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq
    from tqdm import tqdm

    from jdof_pipe.data.dataset_paths import relative_source
    from jdof_pipe.data.frames import load_triplet
    from jdof_pipe.data.shardfmt import TripletSample
    from jdof_pipe.data.tarwriter import ShardWriter

    p = ctx.params
    triplets, _ = _triplets(ctx)
    root = _root(ctx)
    n = _per_shard(p)
    mine = triplets[int(part) * n:(int(part) + 1) * n]
    rows, bad = [], []
    with ShardWriter(w.path(f"shards/{part}.tar"), p["image_format"], p["jpeg_quality"], atomic=False) as tar:
        for t in tqdm(mine, desc=f"shard {part}", unit="triplet", leave=False, disable=None):
            try:
                prev, cur, nxt = load_triplet(t)
            except UserError as exc:
                if p["on_bad_frame"] == "error":
                    raise
                bad.append({"key": t.key, "reason": str(exc)})
                continue
            meta = {"dataset": t.dataset, "drive": t.drive, "frame": t.frame, "side": t.side,
                    "orig_size": list(t.orig_size), "crop_box": list(t.crop_box)}
            tar.add(TripletSample(t.key, prev, cur, nxt, t.K_array(), meta))
            row = t.to_row()
            row.update({f: relative_source(row[f], root) for f in ("prev", "cur", "next")})
            rows.append(dict(row, shard=f"shards/{part}.tar"))
    pq.write_table(pa.Table.from_pylist(rows, schema=_schema()), w.path(f"index/{part}.parquet"))
    w.path(f"bad/{part}.json").write_text(json.dumps(bad, indent=1) + "\n")


def _schema():
    import pyarrow as pa

    return pa.schema([("key", pa.string()), ("dataset", pa.string()), ("drive", pa.string()), ("frame", pa.int64()),
                      ("side", pa.string()), ("prev", pa.string()), ("cur", pa.string()), ("next", pa.string()),
                      ("K", pa.list_(pa.float64())), ("orig_w", pa.int64()), ("orig_h", pa.int64()),
                      ("width", pa.int64()), ("height", pa.int64()), ("crop_box", pa.list_(pa.int64())),
                      ("shard", pa.string())])


def _finalize(ctx: Context, w: PartWriter) -> None:
    import pyarrow.parquet as pq

    from jdof_pipe.parquetio import concat_parts

    parts = ctx.entry.parts()
    table = concat_parts(ctx.entry, "index")
    pq.write_table(table, w.path("triplets.parquet"))
    shards, bad = [], []
    keys = table.column("key").to_pylist()
    shard_col = table.column("shard").to_pylist()
    for p in parts:
        name = f"shards/{p}.tar"
        shards.append({"path": name, "count": shard_col.count(name), "keys": [k for k, s in zip(keys, shard_col) if s == name]})
        bad += json.loads(ctx.entry.file(f"bad/{p}.json").read_text())
    _, skipped = _triplets(ctx)
    if not keys:
        example = bad[0]["reason"] if bad else "none"
        raise UserError(f"stage shard: every one of the {len(bad)} triplets was skipped as a bad frame "
                        f"(on_bad_frame: skip), so the dataset is empty; e.g. {example}")
    w.path("shards.json").write_text(json.dumps(shards, indent=1) + "\n")
    summary = {"triplets": len(keys), "shards": len(parts),
               "skipped_no_neighbour": len(skipped), "skipped": [dataclasses.asdict(s) for s in skipped],
               "bad_frames_skipped": len(bad), "bad_frames": bad}
    w.path("summary.json").write_text(json.dumps(summary, indent=1) + "\n")


def _notes(entry: Any) -> list[str]:
    """The skipped split entries and bad frames, one console line each kind (the lists: summary.json)."""
    s = (entry.meta() or {}).get("summary") or json.loads(entry.file("summary.json").read_text())
    out = []
    if s["skipped_no_neighbour"]:
        out.append(f"skipped {s['skipped_no_neighbour']} split entries (e.g. {s['skipped'][0]['key']}: "
                   f"{s['skipped'][0]['reason']}); the list is in {entry.file('summary.json')}")
    if s["bad_frames_skipped"]:
        out.append(f"skipped {s['bad_frames_skipped']} bad frames (e.g. {s['bad_frames'][0]['key']}); "
                   f"the list is in {entry.file('summary.json')}")
    return out


STAGE = Stage(
    name="shard", version="1", doc=__doc__.splitlines()[0].split(": ", 1)[1],
    params=PARAMS, outputs=["triplets.parquet", "shards.json", "summary.json", "shards/*.tar", "index/*.parquet"],
    parts=_parts, run_part=_run_part, finalize=_finalize, inputs=_inputs, key_extra=_key_extra,
    validate=_validate, notes=_notes, resources=Resources(cpus=1, mem="4G", time="02:00:00"),
)
