"""The cache invariant ("no partial part ever looks complete") and a thread that polls it.

:func:`entry_problems` reads an entry directory the way a reader would: every part marker must parse,
name files that exist with the recorded sha256, and an entry whose meta says ``complete`` must have a
marker for every part. :class:`Poller` checks it over and over while a process writes the entry.
"""

from __future__ import annotations

import hashlib
import json
import threading
import time
from pathlib import Path


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def entry_problems(entry_dir: Path) -> tuple[list[str], int, bool]:
    """``(problems, part markers seen, meta says complete)`` for the entry at ``entry_dir``
    (an absent entry has no problems)."""
    problems: list[str] = []
    parts_dir = entry_dir / "parts"
    markers = sorted(parts_dir.glob("*.json")) if parts_dir.is_dir() else []
    for marker in markers:
        try:
            files = json.loads(marker.read_text())["files"]
        except FileNotFoundError:
            continue  # dropped by a repair between glob and read
        except (json.JSONDecodeError, KeyError, UnicodeDecodeError) as exc:
            problems.append(f"{marker.name}: unreadable marker ({type(exc).__name__})")
            continue
        for rel, digest in files.items():
            path = entry_dir / rel
            if not path.is_file():
                problems.append(f"{marker.name}: {rel} missing")
            elif _sha256(path) != digest:
                problems.append(f"{marker.name}: {rel} checksum mismatch")
    try:
        meta = json.loads((entry_dir / "meta.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        meta = None  # meta.json is written atomically: a parse error would surface in the CLI's verify
    complete = bool(meta) and meta.get("status") == "complete"
    if complete:
        done = {m.stem for m in markers}
        missing = [p for p in meta.get("parts", []) if p not in done]
        if missing:
            problems.append(f"meta says complete but parts {missing[:4]} have no marker")
    return problems, sum(1 for m in markers if m.stem != "_final"), complete


def cache_problems(root: Path) -> list[str]:
    """:func:`entry_problems` over every ``<root>/<stage>/<key>`` entry (e.g. the masks the trainer's
    refresh creates), prefixed with ``stage/key``."""
    out = []
    for meta in sorted(root.glob("*/*/meta.json")):
        out += [f"{meta.parent.parent.name}/{meta.parent.name}: {p}" for p in entry_problems(meta.parent)[0]]
    return out


def work_started(entry_dir: Path) -> bool:
    """Whether any part has been staged (or committed) in the entry yet."""
    staging, parts = entry_dir / ".staging", entry_dir / "parts"
    return (staging.is_dir() and any(staging.iterdir())) or parts.is_dir()


class Poller:
    """``with Poller(entry_dir) as p: ...``: checks :func:`entry_problems` every ``interval`` s.

    ``checks`` counts the observations, ``problems`` keeps the first few violations seen (with the
    time since start), ``max_parts`` the most part markers seen at once.
    """

    def __init__(self, entry_dir: Path, interval: float = 0.01) -> None:
        self.entry_dir, self.interval = entry_dir, interval
        self.checks = 0
        self.max_parts = 0
        self.problems: list[str] = []
        self.first_meta: float | None = None  # seconds from start until meta.json appeared
        self.first_work: float | None = None  # ... until a part was first staged
        self.first_complete: float | None = None  # ... until meta said complete
        self.marker_times: dict[str, float] = {}  # part -> seconds until its marker was first seen
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._t0 = time.perf_counter()

    def _loop(self) -> None:
        while not self._stop.is_set():
            self.check_once()
            time.sleep(self.interval)

    def check_once(self) -> None:
        problems, n, complete = entry_problems(self.entry_dir)
        now = time.perf_counter() - self._t0
        if self.first_meta is None and (self.entry_dir / "meta.json").exists():
            self.first_meta = now
        if self.first_work is None and work_started(self.entry_dir):
            self.first_work = now
        if self.first_complete is None and complete:
            self.first_complete = now
        self.checks += 1
        self.max_parts = max(self.max_parts, n)
        parts = self.entry_dir / "parts"
        if parts.is_dir():
            for m in parts.glob("*.json"):
                self.marker_times.setdefault(m.stem, now)
        if problems and len(self.problems) < 5:
            self.problems.append(f"t={now:.2f}s: {'; '.join(problems[:3])}")

    def timeline(self) -> list[float] | None:
        """Seconds from the first part being staged to each part marker (in order of appearance), then
        to the entry's completion; None if the run did not complete."""
        if self.first_work is None or self.first_complete is None:
            return None
        parts = sorted(t for p, t in self.marker_times.items() if p != "_final")
        return [max(0.0, t - self.first_work) for t in parts] + [self.first_complete - self.first_work]

    def __enter__(self) -> "Poller":
        self._t0 = time.perf_counter()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.check_once()  # one last look after the writer is gone
