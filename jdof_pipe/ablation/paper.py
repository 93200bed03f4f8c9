"""The paper's ablation, Table 1 (``tab:result_abl``): KITTI Eigen split, no pretraining.

Rows ``(kind, bilateral, T_R, metrics)`` in the paper's order: M = Monodepth2, S = the
segmentation-based method, BiE = the bilateral re-projection error, T_R = the minimum region
area (px at 352x1216). Shown as reference rows: a synthetic-world run is laid out the same way but
its numbers are not comparable to these.
"""

from __future__ import annotations

from jdof_pipe.metrics import DEPTH_KEYS

_TABLE = (
    ("M", False, None, (0.1150, 0.9030, 4.8630, 0.1930, 0.877, 0.959, 0.981)),
    ("S", False, 1000, (0.1050, 0.7820, 4.5980, 0.1810, 0.886, 0.967, 0.984)),
    ("S", False, 3000, (0.0970, 0.6470, 3.9910, 0.1690, 0.899, 0.968, 0.984)),
    ("S", False, 5000, (0.0980, 0.6450, 3.9980, 0.1670, 0.901, 0.970, 0.988)),
    ("M", True, None, (0.1120, 0.7880, 4.6020, 0.1900, 0.873, 0.961, 0.981)),
    ("S", True, 1000, (0.1020, 0.6900, 4.2180, 0.1701, 0.898, 0.969, 0.987)),
    ("S", True, 3000, (0.0950, 0.6180, 3.9400, 0.1680, 0.904, 0.969, 0.988)),
    ("S", True, 5000, (0.0960, 0.6390, 3.9720, 0.1689, 0.900, 0.968, 0.985)),
)

#: ``[(kind, bilateral, min_area, {abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3})]``
PAPER_ABLATION: list[tuple[str, bool, int | None, dict[str, float]]] = [
    (kind, bie, t_r, dict(zip(DEPTH_KEYS, values))) for kind, bie, t_r, values in _TABLE]


def row_label(kind: str, bilateral: bool, min_area: int | None) -> str:
    """The paper's row name, e.g. ``S (with BiE) T_R=3000``."""
    name = f"{kind} ({'with' if bilateral else 'w/o'} BiE)"
    return name if min_area is None else f"{name} T_R={min_area}"
