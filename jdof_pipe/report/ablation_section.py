"""The report's ablation section: the study's table (``ablation.json``) and the ordering verdict."""

from __future__ import annotations

import html
from typing import Any, Mapping

from jdof_pipe.ablation.table import COLUMNS, abs_rel_by_key, spread_by_key, table_rows
from jdof_pipe.metrics import HIGHER_IS_BETTER
from jdof_pipe.ablation.verdict import ordering_checks, overall
from jdof_pipe.report.page import note, section
from jdof_pipe.report.tables import html_table

_FMT = {"epe": ".3f", "fl_all": ".2f"}


def _cell(v: float | None, key: str) -> str:
    return "<td>&ndash;</td>" if v is None else f"<td>{v:{_FMT.get(key, '.4f')}}</td>"


def ablation_section(results: Mapping[str, Any]) -> str:
    """Table (variants, baselines, the paper's KITTI rows as reference) and the four claims."""
    rows = table_rows(results)
    headers = ["Method", "T<sub>R</sub>"] + [
        f'<span class="{"high" if k in HIGHER_IS_BETTER else "low"}">{html.escape(n)}</span>' for k, n in COLUMNS]
    body_rows = []
    for r in rows:
        px = r.extra.get("min_area_px")
        t_r = "&ndash;"
        if r.key is not None and r.key[2] is not None:
            t_r = str(r.key[2]) + (f"&nbsp;({px:.0f}&nbsp;px)" if px else "")
        body_rows.append((r.label, [f"<td>{t_r}</td>"] + [_cell(r.values.get(k), k) for k, _ in COLUMNS]))
    table = html_table(headers, body_rows, ["ref" if r.group == "paper" else "" for r in rows])
    checks = ordering_checks(abs_rel_by_key(rows, "ours"), abs_rel_by_key(rows, "paper"), spread_by_key(rows))
    items = "".join(f"<li><b>{html.escape(c.claim)}</b>: {html.escape(c.summary())}</li>" for c in checks)
    w, h = results["working_size"]
    intro = (f"{'QUICK SMOKE RUN: the numbers check the machinery only. ' if results['quick'] else ''}"
             f"Synthetic world at {w}x{h}, seeds {results['seeds']} (train seed_offset), the same for every "
             "variant. T_R in px at 352x1216, scaled with the image area. The paper's rows are KITTI figures: "
             "a reference for the layout and the ordering, not comparable numbers.")
    return section("Ablation (paper Table 1 layout)",
                   note(intro) + table + f"<p>{html.escape(overall(checks))}</p><ol>{items}</ol>")
