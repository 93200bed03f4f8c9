"""The whole DAG of the demo, shrunk: `run all` then `results`, through the real CLI and stages."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def test_run_all_then_results(tmp_path: Path) -> None:
    demo = yaml.safe_load((ROOT / "manifests/synthetic-demo.yaml").read_text())
    st = demo["stages"]
    st["synth"]["params"].update(width=128, height=48, drives=2, test_drives=1, frames_per_drive=5, flow2015_pairs=2,
                                 cityscapes_sequences=0)
    st["shard"]["params"].update(width=128, height=48, samples_per_shard=2)
    st["flow-pretrain"]["params"].update(max_steps=2, batch_size=2)
    st["train"]["params"].update(epochs=2, refresh_every=1, batch_size=2, max_steps_per_epoch=1, num_workers=0)
    m = tmp_path / "demo.yaml"
    m.write_text(yaml.safe_dump(demo))
    cli = [sys.executable, "-m", "jdof_pipe.cli.main"]
    res = subprocess.run(cli + ["run", "all", "-m", str(m), "--cache-root", str(tmp_path / "c")],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    for stage in demo["stages"]:
        assert f"{stage} " in res.stdout and "complete" in res.stdout
    out = subprocess.run(cli + ["results", "-m", str(m), "--cache-root", str(tmp_path / "c")],
                         capture_output=True, text=True, timeout=120).stdout
    assert "AbsRel" in out and "untrained" in out and "Fl-all" in out and "report: " in out
    assert "monodepth2" in out and "trained beats monodepth2 on" in out  # train-baseline, scored beside
    assert "Training losses" in out and "lower after training" in out
    assert "masks, epoch 0: segment " in out and "masks, epoch 1: segment " in out  # refresh_every 1
    # both counts come from the real segment entries' summaries (not the missing-entry fallback)
    assert len(re.findall(r"masks, epoch \d: segment \w+ \(\d+ dynamic regions in [1-9]\d* samples[;,)]", out)) == 2
    # the cold start (contact mode, unconfirmed: ignore) puts some pixels in no region; the rigid refresh none
    assert re.search(r"masks, epoch 0: [^\n]* samples, \d+\.\d % of the pixels in no region", out)
    report = Path(out.split("report: ")[1].strip())
    assert report.is_file() and report.stat().st_size > 10_000
    _show_sample_counts_regions(cli, m, tmp_path)
    again = subprocess.run(cli + ["run", "all", "-m", str(m), "--cache-root", str(tmp_path / "c")],
                           capture_output=True, text=True, timeout=120)
    assert again.stdout.count("complete (nothing to do)") == len(demo["stages"])


def _show_sample_counts_regions(cli: list[str], m: Path, tmp_path: Path) -> None:
    """`cache show-sample` on the sample with the most pixels in no region (label 255) of the cold-start
    masks: it counts dynamic regions 1..254 only and states the share of pixels in no region."""
    import json

    import numpy as np

    from jdof_pipe.npzio import load_npz
    from jdof_pipe.segmentation.regions import IGNORE, dynamic_count

    (seg,) = [d for d in (tmp_path / "c" / "segment").iterdir()
              if json.loads((d / "summary.json").read_text())["mode"] == "contact"]
    labels = {k: v for f in sorted(seg.glob("labels/*.npz")) for k, v in load_npz(f).items()}
    key = max(labels, key=lambda k: (labels[k] == IGNORE).mean())
    lab = labels[key]
    res = subprocess.run(cli + ["cache", "show-sample", key, "-m", str(m), "--cache-root", str(tmp_path / "c"),
                                "--out", str(tmp_path / "s.png")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    line = f"{key}: {dynamic_count(lab)} dynamic region(s)"
    if (lab == IGNORE).any():
        line += f", {100 * (lab == IGNORE).mean():.1f} % of the pixels in no region (black)"
    assert line in res.stdout and (tmp_path / "s.png").stat().st_size > 1000
    assert dynamic_count(lab) == len(set(np.unique(lab)) - {0, IGNORE})
