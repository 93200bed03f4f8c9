"""``jdof-pipe results -m M``: the evaluation tables of a manifest's complete entries, as text."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click

from jdof_pipe.cache.entry import Entry
from jdof_pipe.cache.mirror import fetch
from jdof_pipe.cli.common import cache_root_option, manifest_option, open_manifest
from jdof_pipe.train.metrics_log import LOSS_TERMS

DEPTH_COLS = (("abs_rel", "AbsRel"), ("sq_rel", "SqRel"), ("rmse", "RMS"), ("rmse_log", "RMSlog"),
              ("a1", "d1"), ("a2", "d2"), ("a3", "d3"))


def depth_lines(summary: dict[str, Any]) -> list[str]:
    """The paper's depth table: one row per model (and static / dynamic pixels where known)."""
    from jdof_pipe.evaluation.summary import DEPTH_REFERENCES

    head = f"{'model':<22}" + "".join(f"{name:>9}" for _, name in DEPTH_COLS)
    lines = [head, "-" * len(head)]
    first = [m for m in ("trained", *DEPTH_REFERENCES) if m in summary["models"]]
    for model in first + sorted(set(summary["models"]) - set(first)):
        m = summary["models"][model]
        for part in ("all", "static", "dynamic"):
            vals = m.get(part)
            if vals:
                label = model if part == "all" else f"  {part} pixels"
                lines.append(f"{label:<22}" + "".join(f"{vals[k]:>9.3f}" for k, _ in DEPTH_COLS))
    return lines


def flow_lines(summary: dict[str, Any]) -> list[str]:
    head = f"{'model':<22}{'mask':>6}{'EPE':>9}{'Fl-all %':>10}{'Fl-bg %':>9}{'Fl-fg %':>9}"
    lines = [head, "-" * len(head)]

    def fmt(v: Any, spec: str) -> str:
        return f"{v:{spec}}" if isinstance(v, (int, float)) else f"{'-':>{spec.split('.')[0]}}"
    for model, masks in summary["models"].items():
        for mask, v in masks.items():
            lines.append(f"{model:<22}{mask:>6}{fmt(v.get('epe'), '9.3f')}{fmt(v.get('fl_all'), '10.2f')}"
                         f"{fmt(v.get('fl_bg'), '9.2f')}{fmt(v.get('fl_fg'), '9.2f')}")
    return lines


def train_lines(summary: dict[str, Any]) -> list[str]:
    """Loss terms: first / final epoch means of the metrics log and the loss probe's initial /
    final values (same samples, same masks: ``jdof_pipe.train.probe``); a term that is zero
    throughout (e.g. smooth at weight 0) is left out."""
    probe = summary.get("probe") or {}
    cols = [("first epoch", summary.get("first_epoch") or {}), ("final epoch", summary.get("final_epoch") or {}),
            ("probe initial", probe.get("initial") or {}), ("probe final", probe.get("final") or {})]
    terms = [t for t in LOSS_TERMS if any(c.get(t) for _, c in cols)]
    head = f"{'term':<10}" + "".join(f"{name:>15}" for name, _ in cols)
    lines = [head, "-" * len(head)]
    for t in terms:
        lines.append(f"{t:<10}" + "".join(f"{c[t]:>15.4f}" if t in c else f"{'-':>15}" for _, c in cols))
    if probe.get("initial") and probe.get("final"):
        lower = [t for t in terms if probe["final"].get(t, 0.0) < probe["initial"].get(t, 0.0)]
        higher = [t for t in terms if t not in lower]
        lines.append(f"probe ({probe.get('samples')} samples, mask entry {probe.get('mask_entry')}): lower after "
                     f"training: {', '.join(lower) or 'none'}"
                     + (f"; not lower: {', '.join(higher)}" if higher else ""))
    return lines


def quality_text(seg: dict[str, Any], max_regions: int | None = None) -> str:
    """``"; recall 0.62 precision 0.71 (>= 4 px)"`` from a segment summary's ``quality`` block
    (the synthetic world's GT; ``-`` for a ratio over no pixels), ``""`` where it has none. With the
    training's ``max_regions`` also the pair for the regions it uses (the summary's ``capped``)."""
    q = seg.get("quality")
    if not isinstance(q, dict):
        return ""

    def ratio(v: Any) -> str:
        return f"{v:.2f}" if isinstance(v, (int, float)) else "-"
    text = (f"; recall {ratio(q.get('recall'))} precision {ratio(q.get('precision'))} "
            f"(>= {q.get('visible_motion_px', 4.0):g} px)")
    capped = (q.get("capped") or {}).get(str(max_regions)) if max_regions is not None else None
    if isinstance(capped, dict):
        text += (f"; as trained, the {max_regions} largest per sample: recall {ratio(capped.get('recall'))} "
                 f"precision {ratio(capped.get('precision'))}")
    return text


def mask_lines(cache_root: Path, mask_entries: dict[str, str], max_regions: int | None = None) -> list[str]:
    """One line per run of epochs that trained on the same mask entry (``summary.json``
    ``mask_entries``: ``{epoch: segment key}``): its dynamic regions and samples, from the segment
    entry's own ``summary.json`` (every sample has one primary region, so dynamic = regions -
    samples; the share of pixels in no region where there are any), and on the synthetic world the masks' recall and precision (:func:`quality_text`; with
    the training's ``max_regions`` also those of the regions it uses). A
    refresh whose masks hold no dynamic region shows as 0: the method then trains every sample as
    one static region."""
    runs: list[tuple[int, int, str]] = []
    for epoch, key in sorted(((int(e), k) for e, k in mask_entries.items())):
        if runs and runs[-1][2] == key and runs[-1][1] == epoch - 1:
            runs[-1] = (runs[-1][0], epoch, key)
        else:
            runs.append((epoch, epoch, key))
    lines = []
    for first, last, key in runs:
        epochs = f"epoch {first}" if first == last else f"epochs {first}-{last}"
        try:
            seg_entry = Entry(Path(cache_root), "segment", key)
            fetch(seg_entry, "summary.json")  # a remote cache: from the store
            seg = json.loads(seg_entry.file("summary.json").read_text())
            counts = f"{seg['regions'] - seg['samples']} dynamic regions in {seg['samples']} samples"
            if seg.get("ignored_fraction"):  # segment param unconfirmed: ignore
                counts += f", {100 * seg['ignored_fraction']:.1f} % of the pixels in no region"
            counts += quality_text(seg, max_regions)
        except (OSError, ValueError, KeyError, TypeError):
            counts = "its summary.json is not in the cache"
        lines.append(f"masks, {epochs}: segment {key} ({counts})")
    return lines


@click.command("results")
@manifest_option
@cache_root_option
def results(manifest_path: Path, cache_root: str | None) -> None:
    """Print the training loss terms (epoch means and the loss probe), the depth and flow tables of the
    manifest's evaluation entries and the report's path."""
    from jdof_pipe.evaluation.summary import DEPTH_REFERENCES
    from jdof_pipe.resolve import resolve
    from jdof_pipe.train.summary_file import read_train_summary

    manifest, registry = open_manifest(manifest_path, cache_root)
    nodes = resolve(manifest, registry)
    for node in nodes.values():
        if node.entry.meta_problem():
            click.echo(f"skipped {node.name} {node.key}: its meta.json is unreadable "
                       "(`jdof-pipe cache verify --repair` moves it aside, `run` rebuilds it)", err=True)
    shown = False
    for name in ("train", "evaluate-depth", "evaluate-flow"):  # a remote cache: their summaries from the store
        if name in nodes and nodes[name].entry.is_complete():
            fetch(nodes[name].entry, "summary.json")
    train = nodes.get("train")
    summary = read_train_summary(train.entry) if train is not None and train.entry.is_complete() else None
    if summary is not None:
        click.echo(f"\nTraining losses (train {train.entry.key}, {summary.get('steps', '?')} steps):")
        masks = mask_lines(manifest.cache_root, summary.get("mask_entries") or {}, train.params.get("max_regions"))
        for line in train_lines(summary) + masks:
            click.echo("  " + line)
        shown = True
    for stage, title, fn in (("evaluate-depth", "Depth", depth_lines), ("evaluate-flow", "Optical flow", flow_lines)):
        node = nodes.get(stage)
        if node is None or not node.entry.is_complete():
            continue
        summary = json.loads(node.entry.file("summary.json").read_text())
        extra = ""
        if stage == "evaluate-depth":
            extra = f" ({summary['frames']} frames, protocol {summary['protocol'].get('name', '')})"
        click.echo(f"\n{title}{extra}:")
        for line in fn(summary):
            click.echo("  " + line)
        for ref in DEPTH_REFERENCES:
            if f"trained_beats_{ref}" in summary:
                names = dict(DEPTH_COLS)
                better = [names.get(k, k) for k, v in summary[f"trained_beats_{ref}"].items() if v]
                click.echo(f"  trained beats {ref} on {len(better)} of 7 metrics: {', '.join(better) or 'none'}")
        shown = True
    report = nodes.get("report")
    if report is not None and report.entry.is_complete():
        click.echo(f"\nreport: {report.entry.file('report.html')}")
        shown = True
    if not shown:
        click.echo("no complete evaluation entries yet: run `jdof-pipe run all -m ...` first")
