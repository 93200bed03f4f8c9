"""Stage ``report``: one self-contained HTML page of a run's results.

Inputs:    ``depth`` -> ``evaluate-depth``; ``flow`` -> ``evaluate-flow`` (unless ``flow: false``);
           ``train`` -> ``train``; with ``masks`` (and a train method that segments, i.e. not
           ``monodepth2``) also ``segment`` and ``shards`` -> ``shard`` for the masks section.
Params:    ``title``, ``samples`` (sample rows per section), ``flow``, ``masks``, ``ablation`` (an
           ``ablation.json`` written by ``jdof-pipe ablation``: its table comes first; its content is
           hashed into the key).
Outputs:   ``report.html``: depth and flow tables in the paper's layout (AbsRel, SqRel, RMS, RMSlog,
           d1-d3; EPE, Fl-bg, Fl-fg, Fl-all) with the paper's KITTI figures as reference rows, the
           static / dynamic split, loss curves, and per sample: frame, predicted depth (colour map),
           GT, error map, flow (colour wheel), motion regions, masks. Images are embedded base64 PNGs.
Resources: 1 cpu, one part.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from jdof_pipe.manifest.model import Manifest
from jdof_pipe.stage import Context, Param, PartWriter, Resources, Stage

PARAMS = {
    "title": Param("jdof-pipe report", str, "page title"),
    "samples": Param(4, int, "sample rows per section", minimum=0),
    "flow": Param(True, bool, "include the evaluate-flow results"),
    "masks": Param(True, bool, "include the training motion masks (segment entries)"),
    "ablation": Param(None, (str, type(None)), "an ablation.json (from `jdof-pipe ablation`) whose table the "
                      "report shows first (null = none)", keyed=False),
}


def _inputs(params: Mapping[str, Any], manifest: Manifest) -> dict[str, str]:
    roles = {"depth": "evaluate-depth", "train": "train"}
    if params["flow"]:
        roles["flow"] = "evaluate-flow"
    if params["masks"] and manifest.stage_params.get("train", {}).get("method") != "monodepth2":
        roles.update(segment="segment", shards="shard")
    return roles


def _ablation_file(params: Mapping[str, Any], manifest: Manifest) -> Path:
    """The ``ablation`` param's file (relative to the manifest's folder); a UserError if missing."""
    from jdof_pipe.errors import UserError

    path = Path(params["ablation"]).expanduser()
    path = path if path.is_absolute() else manifest.path.parent / path
    if not path.is_file():
        raise UserError(f"{manifest.where('stages', 'report', 'params', 'ablation')}: stages.report.params.ablation: "
                        f"no such file: {path}")
    return path


def _key_extra(params: Mapping[str, Any], manifest: Manifest) -> dict[str, Any]:
    if params["ablation"] is None:
        return {}
    from jdof_pipe.cache.keys import sha256_file

    return {"ablation_sha256": sha256_file(_ablation_file(params, manifest))}


def _load_ablation(ctx: Context) -> dict[str, Any]:
    import json

    from jdof_pipe.errors import UserError

    path = _ablation_file(ctx.params, ctx.manifest)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: not an ablation.json ({exc})") from None
    if not isinstance(data, dict) or data.get("generated_by") != "jdof-pipe ablation":
        raise UserError(f"{path}: not an ablation.json (written by `jdof-pipe ablation`)")
    return data


def _run_part(ctx: Context, part: str, w: PartWriter) -> None:
    from jdof_pipe.report import ReportInputs, build_report

    ins = ctx.inputs
    segment = ins.get("segment")
    min_area = (segment.meta() or {}).get("params", {}).get("min_area") if segment is not None else None
    ablation = _load_ablation(ctx) if ctx.params["ablation"] is not None else None
    inputs = ReportInputs(depth=ins.get("depth"), flow=ins.get("flow"), train=ins.get("train"), segment=segment,
                          shards=ins.get("shards"), min_area=min_area, ablation=ablation)
    title = f"{ctx.params['title']} ({ctx.manifest.name})" if ctx.manifest.name else ctx.params["title"]
    w.path("report.html").write_text(build_report(inputs, title, ctx.params["samples"]), encoding="utf-8")


STAGE = Stage(
    name="report", version="1", doc="a self-contained HTML report: metric tables, loss curves, sample pictures",
    params=PARAMS, outputs=["report.html"], parts=lambda ctx: ["report"], run_part=_run_part, inputs=_inputs,
    notes=lambda entry: [f"the report: {entry.file('report.html')}"],
    key_extra=_key_extra,
    resources=Resources(cpus=1, mem="2G", time="00:20:00"), sharded=False,
)
