"""``jdof-pipe cache show-sample`` and ``cache query``: look at what the segmentation produced."""

from __future__ import annotations

from pathlib import Path

import click

from jdof_pipe.cli.common import cache_root_option, manifest_option, open_manifest
from jdof_pipe.errors import UserError


def _complete_nodes(manifest_path: Path, cache_root: str | None, stages: list[str]):
    from jdof_pipe.resolve import resolve

    manifest, registry = open_manifest(manifest_path, cache_root)
    nodes = resolve(manifest, registry, [s for s in stages if s in manifest.stages] or None)
    out = {}
    for s in stages:
        if s in nodes and nodes[s].entry.is_complete():
            out[s] = nodes[s].entry
    return out


@click.command("show-sample")
@click.argument("key")
@manifest_option
@cache_root_option
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True, help="PNG to write.")
def show_sample(key: str, manifest_path: Path, cache_root: str | None, out: Path) -> None:
    """Draw sample KEY: frame t | flow t->t+1 (colour wheel) | motion regions over the frame."""
    import cv2
    import numpy as np

    from jdof_pipe.data.shard_entry import iter_part_frames, shard_list
    from jdof_pipe.data.triplet import sanitize_key
    from jdof_pipe.flow.layout import load_flows
    from jdof_pipe.segmentation.layout import load_labels
    from jdof_pipe.segmentation.regions import IGNORE, dynamic_count
    from jdof_pipe.viz.flow_color import flow_to_rgb
    from jdof_pipe.viz.overlay import overlay_labels, side_by_side

    sanitize_key(key)
    entries = _complete_nodes(manifest_path, cache_root, ["shard", "flow", "segment"])
    if "shard" not in entries:
        raise UserError("the manifest's shard stage is not complete: run `jdof-pipe run shard -m ...` first")
    shards = entries["shard"]
    part = next((r["part"] for r in shard_list(shards) if key in r["keys"]), None)
    if part is None:
        raise UserError(f"sample {key!r} is not in shard entry {shards.key}")
    sample = next(s for s in iter_part_frames(shards, part) if s["key"] == key)
    panels = [sample["cur"]]
    if "flow" in entries:
        flow = load_flows(entries["flow"], part)[key].astype(np.float32)
        panels.append(flow_to_rgb(flow))
    if "segment" in entries:
        labels = load_labels(entries["segment"], part)[key]
        panels.append(overlay_labels(sample["cur"], labels))
        ignored = float((labels == IGNORE).mean())
        click.echo(f"{key}: {dynamic_count(labels)} dynamic region(s)"
                   + (f", {100 * ignored:.1f} % of the pixels in no region (black)" if ignored else ""))
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{out}: cannot create its folder ({exc.strerror or exc})") from None
    if not cv2.imwrite(str(out), cv2.cvtColor(side_by_side(panels), cv2.COLOR_RGB2BGR)):
        raise UserError(f"{out}: cannot write the PNG")
    click.echo(f"wrote {out} ({len(panels)} panels: frame{', flow' if 'flow' in entries else ''}"
               f"{', regions' if 'segment' in entries else ''})")


@click.command("query")
@click.argument("expression", metavar="FILTER")
@manifest_option
@cache_root_option
def query(expression: str, manifest_path: Path, cache_root: str | None) -> None:
    """List sample keys whose region statistics match FILTER, e.g. "dynamic >= 2".

    Columns: dynamic, regions, dynamic_area, dynamic_fraction, max_dynamic_fraction;
    ops: >= <= == != > <; clauses joined by 'and' / 'or'.
    """
    from jdof_pipe.regions_query import query_keys

    entries = _complete_nodes(manifest_path, cache_root, ["segment"])
    if "segment" not in entries:
        raise UserError("the manifest's segment stage is not complete: run `jdof-pipe run segment -m ...` first")
    keys = query_keys(entries["segment"].file("regions.parquet"), expression)
    for k in keys:
        click.echo(k)
    click.echo(f"{len(keys)} samples", err=True)
