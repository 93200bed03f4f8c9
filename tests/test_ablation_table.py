"""The study's table, ordering verdict, Markdown and report section, from hand-made results."""

from __future__ import annotations

import json
import math
from html.parser import HTMLParser

import pytest

from jdof_pipe.ablation.markdown import render_markdown
from jdof_pipe.ablation.paper import PAPER_ABLATION
from jdof_pipe.ablation.table import COLUMNS, abs_rel_by_key, spread_by_key, table_rows
from jdof_pipe.ablation.verdict import ordering_checks, overall
from jdof_pipe.metrics import DEPTH_KEYS
from jdof_pipe.report.ablation_section import ablation_section

ROWS = [("m-nobie", "M (w/o BiE)", "M", False, None), ("s-nobie-1000", "S (w/o BiE)", "S", False, 1000),
        ("s-nobie-3000", "S (w/o BiE)", "S", False, 3000), ("s-nobie-5000", "S (w/o BiE)", "S", False, 5000),
        ("m-bie", "M (with BiE)", "M", True, None), ("s-bie-1000", "S (with BiE)", "S", True, 1000),
        ("s-bie-3000", "S (with BiE)", "S", True, 3000), ("s-bie-5000", "S (with BiE)", "S", True, 5000)]
# AbsRel per row, chosen so that every claim of the paper holds (lower = better)
GOOD = {"m-nobie": 0.30, "s-nobie-1000": 0.26, "s-nobie-3000": 0.22, "s-nobie-5000": 0.24,
        "m-bie": 0.28, "s-bie-1000": 0.25, "s-bie-3000": 0.20, "s-bie-5000": 0.23}


def _depth(abs_rel: float) -> dict:
    all_ = {k: abs_rel * (i + 1) if i < 4 else 1.0 - abs_rel / (i - 2) for i, k in enumerate(DEPTH_KEYS)}
    return {"all": all_, "static": {**all_, "abs_rel": abs_rel * 0.9}, "dynamic": {**all_, "abs_rel": abs_rel * 1.5}}


def _run(abs_rel: float, seed: int = 0) -> dict:
    return {"seed_offset": seed, "entries": {"train": f"k{seed}{abs_rel}"}, "wall_seconds": 10.0,
            "train_seconds": 8.0, "eval_seconds": 2.0, "steps": 4, "seconds_per_step": 2.0, "mean_copies": 1.5,
            "depth": _depth(abs_rel), "flow": {"epe": 10 * abs_rel, "fl_all": 100 * abs_rel}}


def results(abs_rel: dict[str, list[float]], quick: bool = False, untrained: float = 0.5) -> dict:
    variants = [{"id": vid, "label": label, "kind": kind, "bilateral": bie, "min_area": t_r,
                 "min_area_px": None if t_r is None else t_r * 0.1244, "overrides": {},
                 "runs": [_run(a, s) for s, a in enumerate(abs_rel[vid])]}
                for vid, label, kind, bie, t_r in ROWS if vid in abs_rel]
    return {"generated_by": "jdof-pipe ablation", "manifest": "manifests/ablation-synthetic.yaml", "quick": quick,
            "started": "2026-01-01T00:00:00+0000", "seed": 0, "seeds": [0], "working_size": [416, 128],
            "samples": 70, "budget_minutes": 60, "estimate_seconds": 2400.0, "total_seconds": 2300.0,
            "report_variant": "s-bie-3000",
            "budget": {"train": {"epochs": 4, "max_steps_per_epoch": 16, "batch_size": 4, "lr_depth": 1e-4,
                                 "lr_pose": 1e-4, "lr_flow": 1e-3, "refresh_every": 2, "models": "demo"}},
            "machine": {"cpu": "Test CPU", "cores": 2, "usable_cores": 2, "torch_threads": 2, "torch": "2.x",
                        "python": "3.11"},
            "shared": {"seconds": 100.0, "entries": {}},
            "protocol": {"depth": {"name": "eigen", "median_scaling": True}, "gt_protocol": "benchmark",
                         "depth_frames": 14, "flow_pairs": 10, "flow_dataset": "synthetic"},
            "baselines": {"untrained": {"depth": _depth(untrained), "flow": {"epe": 9.0, "fl_all": 80.0}},
                          "dis": {"depth": None, "flow": {"epe": 1.5, "fl_all": 12.0}}},
            "variants": variants}


def _checks(res: dict):
    rows = table_rows(res)
    return ordering_checks(abs_rel_by_key(rows, "ours"), abs_rel_by_key(rows, "paper"), spread_by_key(rows))


def test_rows_are_in_the_studys_order_then_baselines_then_the_paper() -> None:
    rows = table_rows(results({k: [v] for k, v in GOOD.items()}))
    assert [r.group for r in rows] == ["ours"] * 8 + ["baseline"] * 2 + ["paper"] * 8
    assert [r.key for r in rows[:8]] == [(k, b, t) for _, _, k, b, t in ROWS]
    assert [r.key for r in rows[10:]] == [(k, b, t) for k, b, t, _ in PAPER_ABLATION]
    s3000 = rows[6].values
    assert s3000["abs_rel"] == 0.20 and s3000["abs_rel_static"] == pytest.approx(0.18)
    assert s3000["abs_rel_dynamic"] == pytest.approx(0.30) and s3000["epe"] == pytest.approx(2.0)
    assert rows[9].values["abs_rel"] is None and rows[9].values["fl_all"] == 12.0  # DIS: flow only
    assert rows[10].values["abs_rel"] == 0.115 and rows[10].values["epe"] is None  # paper: depth only


def test_the_papers_own_numbers_satisfy_every_claim_by_the_papers_margins() -> None:
    paper = {(k, b, t): m["abs_rel"] for k, b, t, m in PAPER_ABLATION}
    checks = ordering_checks(paper, paper)
    assert [c.holds for c in checks] == [True, True, True, True]
    bie = checks[1]
    # (0.112-0.115)/0.115, (0.102-0.105)/0.105, (0.095-0.097)/0.097, (0.096-0.098)/0.098 in %
    assert [c.change_pct for c in bie.comparisons] == pytest.approx([-2.6087, -2.8571, -2.0619, -2.0408], abs=1e-4)
    assert bie.mean_change_pct == pytest.approx(-2.3921, abs=1e-4)
    assert len(checks[0].comparisons) == 6 and len(checks[2].comparisons) == 4 and len(checks[3].comparisons) == 7
    assert overall(checks).startswith("The paper's ordering holds here")


def test_verdict_on_a_study_where_bie_hurts() -> None:
    worse = dict(GOOD, **{"m-bie": 0.31})  # BiE makes M worse: claim 2 fails on one of 4 comparisons
    checks = _checks(results({k: [v] for k, v in worse.items()}))
    assert [c.holds for c in checks] == [True, False, True, True]
    m = checks[1].comparisons[0]
    assert m.text() == "M (with BiE) vs M (w/o BiE)" and m.ours == (0.31, 0.30)
    assert m.change_pct == pytest.approx(100 * 0.01 / 0.30) and m.paper == (0.112, 0.115)
    assert checks[1].summary().startswith("partly holds (3 of 4 comparisons")
    text = overall(checks)
    assert "holds only in part" in text and "3 of 4 claims" in text and "the bilateral error" in text


def test_seed_spread_and_missing_rows() -> None:
    res = results({"m-bie": [0.30, 0.26], "s-bie-3000": [0.27, 0.27]})
    rows = table_rows(res)
    assert rows[0].values["abs_rel"] == pytest.approx(0.28) and rows[0].abs_rel_std == pytest.approx(0.02)
    checks = _checks(res)
    assert checks[0].holds is True and len(checks[0].measured) == 1
    assert checks[0].measured[0].within_spread  # 0.27 vs 0.28: 0.01 apart, spread 0.02 + 0
    assert checks[1].holds is None and checks[1].summary() == "not measured (rows missing)"
    assert checks[0].measured[0].ours == (0.27, pytest.approx(0.28))


def test_markdown_is_generated_complete_and_labels_a_quick_run() -> None:
    res = results({k: [v] for k, v in GOOD.items()}, quick=True, untrained=0.21)
    md = render_markdown(res, "jdof-pipe ablation -m manifests/ablation-synthetic.yaml --quick", "/c/report.html")
    assert md.startswith("# Ablation") and "Generated by `jdof-pipe ablation -m manifests/ablation-synthetic.yaml" \
        " --quick`" in md and "do not edit" in md and "QUICK SMOKE RUN" in md
    table = [ln for ln in md.splitlines() if ln.startswith("| ") and "paper, KITTI" in ln or ln.startswith("| M (")
             or ln.startswith("| S (")]
    assert len(table) == 16
    assert all(ln.count("|") == len(COLUMNS) + 5 for ln in table)  # label, T_R, columns, train s, steps
    assert "| S (with BiE) | 3000 (373) | 0.2000 |" in md
    assert "The paper's ordering holds here: all 4 claims" in md
    # untrained 0.21 beats all but s-bie-3000 (0.20): the caution names the 7 others
    assert "**Caution**: 7 of 8 variants do not beat the untrained network" in md
    assert "**Verdict** (quick run): The paper's ordering holds here" in md and "did not beat the untrained" in md
    assert "Test CPU, 2 cores" in md and "/c/report.html" in md
    full = render_markdown(results({k: [v] for k, v in GOOD.items()}), "cmd")
    assert "QUICK" not in full and "Every variant beats the untrained network" in full
    assert "constant depth" not in full and "did not beat" not in full  # no such row: no such line


def test_a_constant_depth_row_is_a_second_floor() -> None:
    res = results({k: [v] for k, v in GOOD.items()})  # untrained 0.5: every variant beats it
    res["baselines"]["constant"] = {"depth": _depth(0.25), "flow": None}
    md = render_markdown(res, "cmd")
    assert "| constant depth (median-scaled) | - | 0.2500 |" in md
    assert "Every variant beats the untrained network on AbsRel (0.5000)." in md
    # 0.25 is beaten only by s-nobie-3000 (0.22), s-nobie-5000 (0.24), s-bie-3000 (0.20), s-bie-5000 (0.23)
    assert ("**Caution**: 4 of 8 variants do not beat a constant depth (median-scaled) on AbsRel (0.2500): "
            "M (w/o BiE), S (w/o BiE) 1000, M (with BiE), S (with BiE) 1000.") in md
    assert "Training did not beat a constant depth (median-scaled) in every variant" in md
    # the baseline rows keep their order when ablation.json (written with sorted keys) is read back
    back = json.loads(json.dumps(res, sort_keys=True))
    assert [r.label for r in table_rows(back) if r.group == "baseline"] == [
        "untrained network (same init)", "constant depth (median-scaled)", "OpenCV DIS (flow only)"]
    assert render_markdown(back, "cmd") == md


class _Cells(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.rows: list[list[str]] = []
        self._row: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list) -> None:
        if tag == "tr":
            self._row = []

    def handle_data(self, data: str) -> None:
        if self._row is not None and data.strip():
            self._row.append(data.strip())

    def handle_endtag(self, tag: str) -> None:
        if tag == "tr" and self._row is not None:
            self.rows.append(self._row)
            self._row = None


def test_report_section_renders_every_row_with_its_numbers() -> None:
    res = results({k: [v] for k, v in GOOD.items()})
    page = _Cells()
    page.feed(ablation_section(res))
    head, *body = page.rows
    assert head[:3] == ["Method", "T", "R"] or head[0] == "Method"
    assert len(body) == 18
    s3000 = next(r for r in body if r[0] == "S (with BiE)" and r[1] == "3000\xa0(373\xa0px)")  # 3000 x 0.1244
    assert s3000[2] == "0.2000" and float(s3000[-2]) == pytest.approx(2.0) and float(s3000[-1]) == 20.0
    assert all(len(r) == len(COLUMNS) + 2 for r in body)
    numbers = [float(c) for r in body for c in r[2:] if c != "\u2013"]
    assert numbers and all(math.isfinite(x) for x in numbers)
    assert "The paper&#x27;s ordering holds here" in ablation_section(res)


def test_differences_under_one_percent_are_too_close_to_call() -> None:
    flat = {k: 0.300 + 0.0002 * i for i, k in enumerate(GOOD)}  # at most 0.0014 apart: all under 1 %
    checks = _checks(results({k: [v] for k, v in flat.items()}))
    assert all(c.negligible for ch in checks for c in ch.measured)
    assert overall(checks).startswith("The paper's ordering cannot be told here: all 17 row pairs")
    some = dict(GOOD, **{"s-bie-1000": 0.2005})  # only s-bie-3000 vs s-bie-1000 is now under 1 % (0.20 vs 0.2005)
    text = overall(_checks(results({k: [v] for k, v in some.items()})))
    assert text.startswith("The paper's ordering holds here") and "1 of the 17 row pairs" in text
