"""The HTML page around the report's sections: one self-contained file, inline CSS, no scripts."""

from __future__ import annotations

import html
from typing import Sequence

import numpy as np

from jdof_pipe.report.embed import img_tag

CSS = """
body { font-family: system-ui, sans-serif; margin: 24px; color: #1d2330; background: #f7f8fa; }
h1 { font-size: 24px; margin-bottom: 4px; } h2 { font-size: 19px; margin-top: 32px;
  border-bottom: 2px solid #3b6fb6; padding-bottom: 4px; } h3 { font-size: 15px; margin: 18px 0 6px; }
.meta { color: #5a6272; font-size: 13px; } .note { color: #5a6272; font-size: 13px; max-width: 900px; }
table { border-collapse: collapse; margin: 8px 0 12px; background: #fff; font-size: 14px; }
th, td { border: 1px solid #cfd5df; padding: 4px 10px; text-align: right; }
thead th { background: #3b6fb6; color: #fff; } tbody th { text-align: left; background: #eef2f8; }
tr.ref td, tr.ref th { color: #7a808c; font-style: italic; }
span.low::after { content: " \\2193"; } span.high::after { content: " \\2191"; }
.row { display: flex; flex-wrap: wrap; gap: 8px; align-items: flex-start; margin-bottom: 10px; }
figure { margin: 0; background: #fff; border: 1px solid #cfd5df; padding: 4px; }
figcaption { font-size: 12px; color: #404858; padding-top: 2px; }
img { display: block; image-rendering: pixelated; } img.wide { max-width: 100%; }
"""


def figure_row(key: str, panels: Sequence[tuple[str, np.ndarray]], max_width: int = 224) -> str:
    """One sample: a heading with its key and a row of captioned images."""
    figs = "".join(f"<figure>{img_tag(rgb, f'{key}: {cap}', max_width, min_width=200)}"
                   f"<figcaption>{html.escape(cap)}</figcaption></figure>" for cap, rgb in panels)
    return f'<h3>{html.escape(key)}</h3><div class="row">{figs}</div>'


def section(title: str, body: str) -> str:
    return f"<section><h2>{html.escape(title)}</h2>{body}</section>"


def note(text: str) -> str:
    return f'<p class="note">{html.escape(text)}</p>'


def render_page(title: str, subtitle: str, sections: Sequence[str]) -> str:
    """The whole document."""
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>"
            f"<h1>{html.escape(title)}</h1><p class=\"meta\">{html.escape(subtitle)}</p>"
            + "".join(sections) + "</body></html>\n")
