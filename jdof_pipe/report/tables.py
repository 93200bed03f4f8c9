"""Metric tables in the paper's layout: depth (AbsRel, SqRel, RMS, RMSlog | d1, d2, d3) and flow
(EPE noc / all, Fl-bg, Fl-fg, Fl-all)."""

from __future__ import annotations

import html
from typing import Any, Mapping, Sequence

from jdof_pipe.metrics import DEPTH_KEYS

DEPTH_HEADERS = ("AbsRel", "SqRel", "RMS", "RMSlog", "&delta;&lt;1.25", "&delta;&lt;1.25<sup>2</sup>",
                 "&delta;&lt;1.25<sup>3</sup>")
LOWER_IS_BETTER = 4  # the first four depth columns are errors


def _cell(value: Any, fmt: str) -> str:
    return "<td>&ndash;</td>" if value is None else f"<td>{value:{fmt}}</td>"


def html_table(headers: Sequence[str], rows: Sequence[tuple[str, Sequence[str]]], classes: Sequence[str] = ()) -> str:
    """``headers`` (raw HTML) over ``rows`` of ``(label, [cell HTML])``; ``classes`` per row (optional)."""
    head = "".join(f"<th>{h}</th>" for h in headers)
    body = []
    for i, (label, cells) in enumerate(rows):
        cls = f' class="{classes[i]}"' if i < len(classes) and classes[i] else ""
        body.append(f"<tr{cls}><th>{html.escape(label)}</th>{''.join(cells)}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def depth_table(rows: Sequence[tuple[str, Mapping[str, float] | None]], reference: set[str] = frozenset()) -> str:
    """One row per ``(label, metrics)``; metrics keyed by ``DEPTH_KEYS`` (None: a row of dashes)."""
    headers = ["Method"] + [f'<span class="{"low" if i < LOWER_IS_BETTER else "high"}">{h}</span>'
                            for i, h in enumerate(DEPTH_HEADERS)]
    out = []
    for label, m in rows:
        out.append((label, [_cell(None if m is None else m[k], ".3f") for k in DEPTH_KEYS]))
    return html_table(headers, out, ["ref" if label in reference else "" for label, _ in rows])


def flow_table(rows: Sequence[tuple[str, Mapping[str, Any]]], reference: set[str] = frozenset()) -> str:
    """Rows ``(label, {"occ": pooled, "noc": pooled})`` (either may be missing) -> EPE noc / all,
    Fl-bg, Fl-fg, Fl-all (percent, on the occ / all-pixels GT)."""
    headers = ["Method"] + [f'<span class="low">{h}</span>' for h in
                            ("EPE (noc)", "EPE (all)", "Fl-bg (%)", "Fl-fg (%)", "Fl-all (%)")]
    out = []
    for label, figs in rows:
        occ, noc = figs.get("occ") or {}, figs.get("noc") or {}
        out.append((label, [_cell(noc.get("epe"), ".3f"), _cell(occ.get("epe"), ".3f"),
                            _cell(occ.get("fl_bg"), ".2f"), _cell(occ.get("fl_fg"), ".2f"),
                            _cell(occ.get("fl_all"), ".2f")]))
    return html_table(headers, out, ["ref" if label in reference else "" for label, _ in rows])
