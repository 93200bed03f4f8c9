"""Write the study's outputs: ``ablation.json``, the study's HTML report (the ``report`` stage with
its ``ablation`` param) and ``ABLATION.md``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from jdof_pipe.ablation.expand import Run, with_overrides
from jdof_pipe.ablation.markdown import render_markdown
from jdof_pipe.ablation.run import shown_path
from jdof_pipe.atomic import write_text
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run as run_stages


def json_path_for(markdown: Path) -> Path:
    """``docs/ABLATION.md`` -> ``docs/ablation.json``."""
    return markdown.with_name(markdown.stem.lower() + ".json")


def build_report(results: dict[str, Any], runs: list[Run], registry: Registry, json_path: Path,
                 workers: int | None = None) -> Path:
    """Run the ``report`` stage on the report variant's run with the study's table; its HTML path."""
    chosen = [r for r in runs if r.variant.id == results["report_variant"]] or runs[-1:]
    title = "jdof-pipe ablation" + (" (quick smoke run)" if results["quick"] else "")
    m = with_overrides(chosen[0].manifest, {"report": {"ablation": str(json_path.resolve()), "title": title}})
    run_stages(m, registry, ["report"], workers=workers, echo=lambda _: None)
    return resolve(m, registry, ["report"])["report"].entry.file("report.html")


def publish(results: dict[str, Any], runs: list[Run], registry: Registry, markdown: Path, command: str,
            workers: int | None = None) -> tuple[Path, Path, Path]:
    """Write ``ablation.json`` next to ``markdown``, build the report, write ``markdown``; returns the
    three paths (json, report, markdown)."""
    markdown.parent.mkdir(parents=True, exist_ok=True)
    jpath = json_path_for(markdown)
    write_text(jpath, json.dumps(results, indent=1, sort_keys=True) + "\n")
    report = build_report(results, runs, registry, jpath, workers)
    write_text(markdown, render_markdown(results, command, shown_path(report)))
    return jpath, report, markdown
