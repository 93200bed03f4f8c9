"""Assemble the report page from the cache entries it is given."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from jdof_pipe.cache.entry import Entry
from jdof_pipe.report.eval_sections import depth_section, flow_section
from jdof_pipe.report.page import render_page
from jdof_pipe.report.train_sections import masks_section, training_section


@dataclass(frozen=True)
class ReportInputs:
    """The entries a report reads; any may be None (its section is left out).

    ``min_area``: the segmentation's minimum region area (px at 352x1216) for the motion regions
    drawn from predicted flows (None: the segmentation's default). ``ablation``: a study's results
    (``ablation.json`` of ``jdof-pipe ablation``), rendered as the first section."""

    depth: Entry | None = None
    flow: Entry | None = None
    train: Entry | None = None
    segment: Entry | None = None
    shards: Entry | None = None
    min_area: float | None = None
    ablation: Mapping[str, Any] | None = None


def build_report(inputs: ReportInputs, title: str, samples: int = 4) -> str:
    """The self-contained HTML page (tables, curves, sample pictures as embedded PNGs)."""
    sections = []
    if inputs.ablation is not None:
        from jdof_pipe.report.ablation_section import ablation_section

        sections.append(ablation_section(inputs.ablation))
    if inputs.depth is not None:
        sections.append(depth_section(inputs.depth, samples))
    if inputs.flow is not None:
        sections.append(flow_section(inputs.flow, samples, inputs.min_area))
    if inputs.train is not None:
        sections.append(training_section(inputs.train))
    if inputs.segment is not None and inputs.shards is not None:
        sections.append(masks_section(inputs.segment, inputs.shards, inputs.train, samples))
    keys = [f"{e.stage} {e.key}" for e in (inputs.depth, inputs.flow, inputs.train, inputs.segment) if e is not None]
    return render_page(title, "cache entries: " + ", ".join(keys), sections)
