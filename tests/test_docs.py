"""The generated parameter reference in docs/ is what the code declares, and the README stays a guide."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_stage_reference_is_up_to_date() -> None:
    out = subprocess.run([sys.executable, "-m", "jdof_pipe.cli.main", "stages", "--markdown"], capture_output=True,
                         text=True, check=True, timeout=120).stdout
    assert (ROOT / "docs/STAGES.md").read_text() == out, \
        "docs/STAGES.md is out of date: run  jdof-pipe stages --markdown > docs/STAGES.md"


def test_readme_is_a_guide_of_at_most_300_lines_whose_doc_links_exist() -> None:
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 300
    for name in ("docs/STAGES.md", "docs/EXPERIMENTS.md", "docs/TRAINING.md", "docs/DATA.md"):
        assert name in text and (ROOT / name).is_file(), name
