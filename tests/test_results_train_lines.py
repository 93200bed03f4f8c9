"""`jdof-pipe results`: the training-loss table (epoch means and the loss probe) from a train summary,
and the dynamic regions of each mask entry the run trained on."""

from __future__ import annotations

import json
from pathlib import Path

from jdof_pipe.cli.results_cmd import mask_lines, train_lines

SUMMARY = {
    "method": "paper", "bilateral": True, "epochs": 2, "steps": 20, "per_epoch": {}, "mask_entries": {},
    "produces": [],
    "first_epoch": {"ph": 0.8, "flow_dp": 7.0, "flow_net": 3.9, "smooth": 0.0, "total": 5.5},
    "final_epoch": {"ph": 0.4, "flow_dp": 5.0, "flow_net": 4.1, "smooth": 0.0, "total": 5.0},
    "probe": {"samples": 8, "mask_entry": "abc",
              "initial": {"ph": 1.0, "flow_dp": 8.0, "flow_net": 4.0, "smooth": 0.0, "total": 6.0},
              "final": {"ph": 0.9, "flow_dp": 4.0, "flow_net": 4.5, "smooth": 0.0, "total": 5.0}},
}


def test_table_has_a_row_per_nonzero_term_and_names_what_the_probe_lowered() -> None:
    lines = train_lines(SUMMARY)
    assert lines[0].split() == ["term", "first", "epoch", "final", "epoch", "probe", "initial", "probe", "final"]
    rows = {line.split()[0]: line.split()[1:] for line in lines[2:-1]}
    assert list(rows) == ["ph", "flow_dp", "flow_net", "total"]  # smooth is zero throughout
    assert rows["flow_net"] == ["3.9000", "4.1000", "4.0000", "4.5000"]
    assert lines[-1] == ("probe (8 samples, mask entry abc): lower after training: ph, flow_dp, total; "
                         "not lower: flow_net")


def test_without_a_probe_only_the_epoch_means() -> None:
    lines = train_lines({k: v for k, v in SUMMARY.items() if k != "probe"} | {"probe": None})
    assert len(lines) == 2 + 4 and not any(line.startswith("probe (") for line in lines)
    assert lines[2].split() == ["ph", "0.8000", "0.4000", "-", "-"]


def test_report_training_section_shows_the_probe(tmp_path) -> None:
    import json
    import re

    from jdof_pipe.report.train_sections import training_section

    class _Entry:
        key = "k1"

        def file(self, name: str):
            return tmp_path / name

    (tmp_path / "summary.json").write_text(json.dumps(SUMMARY))
    html = training_section(_Entry())  # type: ignore[arg-type]
    cells = re.findall(r"<t[dh][^>]*>([^<]*)</t[dh]>", html)
    final = cells.index("final nets")
    assert cells[final + 1:final + 5] == ["0.9000", "4.0000", "4.5000", "5.0000"]  # ph, flow_dp, flow_net, total
    assert "same 8 samples" in html and "abc" in html


def test_mask_lines_count_each_mask_entrys_dynamic_regions(tmp_path: Path) -> None:
    seg = tmp_path / "segment" / "first"
    seg.mkdir(parents=True)
    # as the segment stage writes it: s0 static + 2 dynamic regions, s1 static + 1, s2 static only
    (seg / "summary.json").write_text(json.dumps({"samples": 3, "regions": 6, "samples_with_dynamic_regions": 2,
                                                  "mean_dynamic_regions": 1.0, "mode": "paper"}))
    lines = mask_lines(tmp_path, {"2": "refreshed", "0": "first", "1": "first", "3": "refreshed"})
    assert lines == ["masks, epochs 0-1: segment first (3 dynamic regions in 3 samples)",
                     "masks, epochs 2-3: segment refreshed (its summary.json is not in the cache)"]
    assert mask_lines(tmp_path, {"0": "first", "1": "other", "2": "first"})[2].startswith("masks, epoch 2: segment first")


def test_mask_lines_show_recall_and_precision_on_the_synthetic_world(tmp_path: Path) -> None:
    base = {"samples": 4, "regions": 9, "samples_with_dynamic_regions": 3, "mean_dynamic_regions": 1.25,
            "mode": "paper"}
    quality = {"visible_motion_px": 4.0, "recall": 0.6249, "precision": 0.7051, "recall_all": 0.5}
    for key, extra in (("synth", {"quality": quality}), ("kitti", {"quality": None, "quality_reason": "no GT"}),
                       ("still", {"quality": {**quality, "recall": None}})):
        (tmp_path / "segment" / key).mkdir(parents=True)
        (tmp_path / "segment" / key / "summary.json").write_text(json.dumps({**base, **extra}))
    lines = mask_lines(tmp_path, {"0": "synth", "1": "kitti", "2": "still"})
    assert lines == ["masks, epoch 0: segment synth (5 dynamic regions in 4 samples; recall 0.62 precision 0.71 "
                     "(>= 4 px))",
                     "masks, epoch 1: segment kitti (5 dynamic regions in 4 samples)",
                     "masks, epoch 2: segment still (5 dynamic regions in 4 samples; recall - precision 0.71 "
                     "(>= 4 px))"]


def test_mask_lines_show_the_quality_of_the_regions_a_capped_training_uses(tmp_path: Path) -> None:
    quality = {"visible_motion_px": 4.0, "recall": 0.72, "precision": 0.57,
               "capped": {"1": {"recall": 0.2, "precision": 0.44}, "3": {"recall": 0.445, "precision": 0.533}}}
    (tmp_path / "segment" / "s").mkdir(parents=True)
    (tmp_path / "segment" / "s" / "summary.json").write_text(json.dumps(
        {"samples": 4, "regions": 9, "mode": "paper", "quality": quality}))
    line = "masks, epoch 0: segment s (5 dynamic regions in 4 samples; recall 0.72 precision 0.57 (>= 4 px)"
    assert mask_lines(tmp_path, {"0": "s"}, 3) == [line + "; as trained, the 3 largest per sample: recall 0.45 "
                                                   "precision 0.53)"]
    assert mask_lines(tmp_path, {"0": "s"}) == [line + ")"]          # no cap: every region is used
    assert mask_lines(tmp_path, {"0": "s"}, 2) == [line + ")"]       # an older summary without that cap
