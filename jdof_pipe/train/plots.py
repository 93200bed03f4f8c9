"""Loss curves drawn with matplotlib (Agg backend, headless) to a PNG: one panel per loss term, two
columns, each ``PANEL`` = (H, W) pixels.

Each panel shows the per-step values (grey), their moving average (colour), labelled axes
(optimiser step, the term's value) and a dashed vertical line wherever the mask entry changes (a
mask refresh). The PNG carries no timestamp, so the same rows give the same bytes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

PANEL = (260, 480)  # (H, W) of one panel, pixels
DPI = 100
COLOURS = ["#1f5ac8", "#288c28", "#c83c1e", "#963c96", "#b4961e"]


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over ``window`` values: ``(N,) -> (N,)`` (shorter windows at the start)."""
    c = np.cumsum(np.concatenate(([0.0], values)))
    idx = np.arange(1, len(values) + 1)
    lo = np.maximum(0, idx - window)
    return (c[idx] - c[lo]) / (idx - lo)


def _panel(ax: Any, name: str, steps: np.ndarray, values: np.ndarray, changes: Sequence[float], colour: str) -> None:
    finite = np.isfinite(values)
    for c in changes:
        ax.axvline(c, color="#aaaaff", linestyle="--", linewidth=1)
    if finite.any():
        lo = float(values[finite].min())
        ax.plot(steps, values, color="#bebebe", linewidth=0.8, label="per step")
        smooth = moving_average(np.nan_to_num(values, nan=lo), max(1, len(values) // 20))
        ax.plot(steps, smooth, color=colour, linewidth=2.0, label="moving average")
    ax.set_title(name, fontsize=10)
    ax.set_xlabel("optimiser step", fontsize=8)
    ax.set_ylabel(name, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, linewidth=0.3, alpha=0.5)


def draw_curves(rows: Sequence[dict[str, Any]], path: Path, terms: Sequence[str]) -> None:
    """Write ``path`` (PNG): a panel per term, two columns; an odd count leaves the last slot blank."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([r["step"] for r in rows], dtype=np.float64)
    masks = [r.get("mask_entry", "") for r in rows]
    changes = [steps[i] for i in range(1, len(rows)) if masks[i] != masks[i - 1]]
    n_rows = max(1, -(-len(terms) // 2))
    fig, axes = plt.subplots(n_rows, 2, figsize=(2 * PANEL[1] / DPI, n_rows * PANEL[0] / DPI), dpi=DPI,
                             squeeze=False)
    try:
        for i, ax in enumerate(axes.flat):
            if i < len(terms):
                _panel(ax, terms[i], steps, np.array([r[terms[i]] for r in rows], dtype=np.float64), changes,
                       COLOURS[i % len(COLOURS)])
            else:
                ax.set_axis_off()
        fig.tight_layout()
        fig.savefig(path, format="png", dpi=DPI, metadata={"Software": None})
    finally:
        plt.close(fig)
