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
    again = subprocess.run(cli + ["run", "all", "-m", str(m), "--cache-root", str(tmp_path / "c")],
                           capture_output=True, text=True, timeout=120)
    assert again.stdout.count("complete (nothing to do)") == len(demo["stages"])
