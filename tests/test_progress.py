"""Progress in logs: off a terminal, long work prints a line every N seconds with done/total, rate
and ETA, and one at the end; a piped ``run`` shows it."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import yaml

from jdof_pipe.progress import LogProgress

ROOT = Path(__file__).resolve().parents[1]


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_a_line_every_interval_with_rate_and_eta_then_one_at_the_end() -> None:
    out, clock = io.StringIO(), Clock()
    bar = LogProgress(100, "train epoch 0", "step", every=10.0, stream=out, clock=clock)
    for _ in range(40):  # 4 steps per second for 10 s: one line at t = 10
        clock.t += 0.25
        bar.update()
    bar.set_postfix(loss="0.5")
    for _ in range(4):
        clock.t += 0.25
        bar.update()
    bar.close()
    lines = out.getvalue().splitlines()
    assert lines == ["train epoch 0: 40/100 steps (40 %), 4.00 steps/s, ETA 15 s",
                     "train epoch 0: 44/100 steps (44 %), 4.00 steps/s, ETA 14 s; loss 0.5"]


def test_resumed_counts_rate_from_the_resume_and_unknown_totals() -> None:
    out, clock = io.StringIO(), Clock()
    bar = LogProgress(None, "predict", "frame", initial=50, every=1.0, stream=out, clock=clock)
    clock.t = 2.0
    bar.update(10)
    assert out.getvalue().splitlines() == ["predict: 60 frames, 5.00 frames/s"]


def test_piped_run_prints_progress_lines(tmp_path: Path) -> None:
    body = {"workers": 1, "datasets": {"synthetic": {"format": "synth"}},
            "stages": {"synth": {"params": {"width": 64, "height": 32, "drives": 2, "frames_per_drive": 3,
                                            "flow2015_pairs": 0, "cityscapes_sequences": 0, "test_drives": 1}}}}
    m = tmp_path / "m.yaml"
    m.write_text(yaml.safe_dump(body))
    env = dict(os.environ, JDOF_PROGRESS_SECONDS="0", PYTHONPATH=str(ROOT))
    res = subprocess.run([sys.executable, "-m", "jdof_pipe.cli.main", "run", "synth", "-m", str(m), "--cache-root",
                          str(tmp_path / "c")], capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("synth: ")]
    assert lines[0].startswith("synth: 1/2 parts (50 %)") and lines[-1].startswith("synth: 2/2 parts (100 %)")
