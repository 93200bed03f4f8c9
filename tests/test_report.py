"""The report stage: a self-contained page (every image an embedded PNG that decodes, no external
reference), tables holding the evaluation's numbers in the paper's layout, and a headless-Chromium
rendering that is not blank."""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.eval_world import run_stages, write_manifest

CHROMIUM = Path("/usr/bin/chromium")


class _Page(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.imgs: list[str] = []
        self.tags: set[str] = set()
        self.rows: list[list[str]] = []
        self._cells: list[str] | None = None
        self._text: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list) -> None:
        self.tags.add(tag)
        if tag == "img":
            self.imgs.append(dict(attrs)["src"])
        elif tag == "tr":
            self._cells = []
        elif tag in ("td", "th") and self._cells is not None:
            self._text = []

    def handle_data(self, data: str) -> None:
        if self._text is not None:
            self._text.append(data)

    def handle_endtag(self, tag: str) -> None:
        if tag in ("td", "th") and self._cells is not None and self._text is not None:
            self._cells.append("".join(self._text).strip())
            self._text = None
        elif tag == "tr" and self._cells is not None:
            self.rows.append(self._cells)
            self._cells = None


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict:
    tmp = tmp_path_factory.mktemp("report")
    m = write_manifest(tmp / "m.yaml", {
        "flow": {"params": {"source": "dis", "dis_preset": "ultrafast"}},
        "segment": {"params": {"min_area": 3000}},
        "export-gt": {"params": {"protocol": "eigen"}},
        "evaluate-depth": {"params": {"untrained": True}},
        "evaluate-flow": {"params": {"untrained": True, "dis": "ultrafast"}},
        "report": {"params": {"samples": 3}}})
    nodes = run_stages(m, ["report"])
    html = nodes["report"].entry.file("report.html").read_text(encoding="utf-8")
    page = _Page()
    page.feed(html)
    return {"html": html, "page": page, "nodes": nodes}


def _row(page: _Page, label: str) -> list[str]:
    return next(r for r in page.rows if r and r[0] == label)


def test_page_is_self_contained_and_images_decode(report: dict) -> None:
    page, html = report["page"], report["html"]
    assert not re.search(r"(https?:|file:)//", html) and "<script" not in html and "<link" not in html
    # depth: 3 rows x 5 panels; flow: the colour key + 3 x 6; the loss curves; masks: 3 x 2
    assert len(page.imgs) == 15 + 1 + 18 + 1 + 6
    for src in page.imgs:
        assert src.startswith("data:image/png;base64,")
        img = cv2.imdecode(np.frombuffer(base64.b64decode(src.split(",", 1)[1]), np.uint8), cv2.IMREAD_COLOR)
        assert img is not None and img.size > 0 and img.std() > 0


def test_tables_hold_the_evaluation_numbers(report: dict) -> None:
    page, nodes = report["page"], report["nodes"]
    header = next(r for r in page.rows if r and r[0] == "Method" and "AbsRel" in r[1])
    assert [h.rstrip(" ↓↑") for h in header[1:5]] == ["AbsRel", "SqRel", "RMS", "RMSlog"]
    depth = json.loads(nodes["evaluate-depth"].entry.file("summary.json").read_text())
    for model, label in (("trained", "ours (trained)"), ("untrained", "untrained network")):
        m = depth["models"][model]["all"]
        assert _row(page, label)[1:8] == [f"{m[k]:.3f}" for k in ("abs_rel", "sq_rel", "rmse", "rmse_log",
                                                                   "a1", "a2", "a3")]
    assert _row(page, "paper (KITTI, reference)")[1] == "0.095"
    flow = json.loads(nodes["evaluate-flow"].entry.file("summary.json").read_text())
    dis = flow["models"]["dis"]
    assert _row(page, "OpenCV DIS (classical)")[1:6] == [
        f"{dis['noc']['epe']:.3f}", f"{dis['occ']['epe']:.3f}", f"{dis['occ']['fl_bg']:.2f}",
        f"{dis['occ']['fl_fg']:.2f}", f"{dis['occ']['fl_all']:.2f}"]
    static = depth["models"]["trained"]["static"]["abs_rel"]
    assert _row(page, "ours (trained): static (3 frames)")[1] == f"{static:.3f}"


def _screenshot(html_path: Path, tmp: Path) -> np.ndarray:
    shot = tmp / "shot.png"
    cmd = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp / 'profile'}", f"--screenshot={shot}", "--window-size=1280,2000",
           html_path.resolve().as_uri()]
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    img = cv2.imread(str(shot), cv2.IMREAD_COLOR)
    assert img is not None, "chromium wrote no screenshot"
    return img


def _looks_blank(img: np.ndarray) -> bool:
    q = (img // 16).astype(np.int32)  # 16 levels per channel, packed into one int per pixel
    colours = np.unique(q[..., 0] * 256 + q[..., 1] * 16 + q[..., 2])
    return float(img.std()) < 15.0 or len(colours) < 64


@pytest.mark.skipif(not CHROMIUM.exists(), reason="/usr/bin/chromium is absent (Debian package chromium)")
def test_chromium_renders_a_non_blank_page(report: dict, tmp_path: Path) -> None:
    img = _screenshot(report["nodes"]["report"].entry.file("report.html"), tmp_path / "r")
    assert img.shape[:2] == (2000, 1280)
    assert not _looks_blank(img)
    blank = tmp_path / "blank.html"
    blank.write_text("<!DOCTYPE html><html><body><p>x</p></body></html>")
    assert _looks_blank(_screenshot(blank, tmp_path / "b"))  # the check above can fail
    shutil.rmtree(tmp_path / "r" / "profile", ignore_errors=True)


def test_depth_colours_near_bright_and_invalid_grey() -> None:
    from jdof_pipe.report.panels import flow_key
    from jdof_pipe.viz.depth_color import INVALID, depth_to_rgb, error_to_rgb
    from jdof_pipe.viz.flow_color import flow_to_rgb

    depth = np.tile(np.linspace(2.0, 80.0, 64), (4, 1))
    depth[:, :4] = 0.0  # no depth
    rgb = depth_to_rgb(depth)
    luma = rgb[0, 4:].astype(float) @ [0.299, 0.587, 0.114]
    assert (np.diff(luma) <= 2.0).all() and luma[0] - luma[-1] > 150  # near (small depth) is bright
    assert (rgb[:, :4] == INVALID).all()
    err = np.array([[0.0, 0.25, 0.5, np.nan]])
    e = error_to_rgb(err, 0.5).astype(float) @ [0.299, 0.587, 0.114]
    assert e[0, 0] < e[0, 1] < e[0, 2] and (error_to_rgb(err, 0.5)[0, 3] == INVALID).all()
    key = flow_key(33)
    assert (key[16, 16] == 255).all()  # zero flow is white
    np.testing.assert_array_equal(key[16, 32], flow_to_rgb(np.array([[[16.0, 0.0]]]), max_flow=16.0)[0, 0])
