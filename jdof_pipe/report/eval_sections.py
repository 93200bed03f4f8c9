"""The report's evaluation sections, from ``evaluate-depth`` / ``evaluate-flow`` entries."""

from __future__ import annotations

import json
from typing import Any

from jdof_pipe.cache.entry import Entry
from jdof_pipe.evaluation.summary import DEPTH_REFERENCES
from jdof_pipe.npzio import load_npz
from jdof_pipe.report.embed import img_tag
from jdof_pipe.report.page import figure_row, note, section
from jdof_pipe.report.panels import depth_panels, flow_key, flow_panels
from jdof_pipe.report.reference import PAPER_DEPTH, PAPER_FLOW, PAPER_LABEL
from jdof_pipe.report.tables import depth_table, flow_table

LABELS = {"trained": "ours (trained)", "untrained": "untrained network", "monodepth2": "monodepth2 (same budget)",
          "constant": "constant depth (median-scaled)", "dis": "OpenCV DIS (classical)"}
ORDER = ("trained", "monodepth2", "untrained", "constant", "dis")


def _ordered(models: dict[str, Any]) -> list[str]:
    return [m for m in ORDER if m in models] + sorted(m for m in models if m not in ORDER)


def _summary(entry: Entry) -> dict[str, Any]:
    return json.loads(entry.file("summary.json").read_text())


def depth_section(entry: Entry, max_samples: int) -> str:
    """Depth table (+ paper reference), static / dynamic split, and sample rows."""
    s = _summary(entry)
    models, proto = s["models"], s["protocol"]
    names = _ordered(models)
    rows = [(LABELS.get(n, n), models[n]["all"]) for n in names] + [(PAPER_LABEL, PAPER_DEPTH)]
    trained = models["trained"]
    body = [note(f"{proto['name']} protocol on {s['frames']} frames ({s['gt_protocol']} GT): depth "
                 f"{proto['min_depth']:g}-{proto['max_depth']:g} m, Garg crop {'on' if proto['garg_crop'] else 'off'}, "
                 + ("per-image median scaling (ratio median "
                    f"{trained['ratio_median']:.3f}, std {trained['ratio_std']:.3f})" if proto["median_scaling"]
                    else "no median scaling") + "; metrics per image, then averaged."),
            depth_table(rows, {PAPER_LABEL})]
    for ref in DEPTH_REFERENCES:
        if f"trained_beats_{ref}" in s:
            won = [k for k, v in s[f"trained_beats_{ref}"].items() if v]
            body.append(note(f"trained beats the {LABELS[ref]} on {len(won)} of 7 metrics"
                             + (f" ({', '.join(won)})" if won else "") + "."))
    split = [(f"{LABELS.get(n, n)}: {part} ({models[n][f'frames_{part}']} frames)", models[n][part])
             for n in names for part in ("static", "dynamic") if models[n][part] is not None]
    if split:
        body += ["<h3>Static and dynamic pixels</h3>",
                 note("Moving-object pixels from the ground-truth object masks; one median-scaling ratio per "
                      "frame over all valid pixels."), depth_table(split)]
    for key in s["samples"][:max_samples]:
        body.append(figure_row(key, depth_panels(load_npz(entry.file(f"samples/{key}.npz")))))
    return section("Depth", "".join(body))


def flow_section(entry: Entry, max_samples: int, min_area: float | None = None) -> str:
    """Flow table (+ paper reference) and sample rows."""
    s = _summary(entry)
    models = s["models"]
    rows = [(LABELS.get(n, n), models[n]) for n in _ordered(models)]
    rows.append((PAPER_LABEL, {"occ": {"epe": PAPER_FLOW["epe"], "fl_all": PAPER_FLOW["fl_all"]}}))
    body = [note(f"KITTI Flow 2015 layout, {s['dataset']} / {s['split']}: {s['samples']} pairs. EPE: mean of "
                 "per-image end-point errors; Fl: outliers (EPE > 3 px and > 5 % of |GT|) pooled over all "
                 "pixels; bg / fg by obj_map; all = the occ GT."), flow_table(rows, {PAPER_LABEL}),
            f'<div class="row"><figure>{img_tag(flow_key(), "flow colour key", min_width=64)}<figcaption>'
            "flow colour key (hue: direction, saturation: magnitude)</figcaption></figure></div>"]
    for key in s["sample_keys"][:max_samples]:
        body.append(figure_row(key, flow_panels(load_npz(entry.file(f"samples/{key}.npz")), min_area)))
    return section("Optical flow", "".join(body))
