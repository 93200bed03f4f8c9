"""``<entry>/slurm/``: the sbatch scripts, per-task logs and ``jobs.json`` of one cache entry.

``jobs.json`` is a list of submissions, oldest first: ``{job_id, script, kind, tasks, num_shards,
n_parts, missing, dependency, submitted}``. The entry folder may exist before its ``meta.json``
(a stage submitted but not started yet): the runner creates ``meta.json`` in it as usual.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from jdof_pipe.atomic import write_json, write_text
from jdof_pipe.cache.entry import Entry
from jdof_pipe.cache.lock import PartLock
from jdof_pipe.errors import UserError


def slurm_dir(entry: Entry) -> Path:
    return entry.path / "slurm"


def jobs_path(entry: Entry) -> Path:
    return slurm_dir(entry) / "jobs.json"


def load_jobs(entry: Entry) -> list[dict[str, Any]]:
    """The recorded submissions (``[]`` when none)."""
    path = jobs_path(entry)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return []
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise UserError(f"{path}: corrupt job record (delete it to forget the submissions)") from None
    if not isinstance(data, list):
        raise UserError(f"{path}: expected a list of submissions")
    return data


def _lock(entry: Entry) -> PartLock:
    return PartLock(entry.path / ".locks" / "_slurm.lock", blocking=True)


def next_script_path(entry: Entry) -> Path:
    """``<entry>/slurm/submit-<n>.sbatch`` with ``n`` one past the highest existing script."""
    folder = slurm_dir(entry)
    taken = [int(p.stem.split("-")[1]) for p in folder.glob("submit-*.sbatch") if p.stem.split("-")[1].isdigit()]
    return folder / f"submit-{max(taken, default=0) + 1}.sbatch"


def write_script(entry: Entry, text: str) -> Path:
    """Write ``text`` as the entry's next ``submit-<n>.sbatch`` (and create ``logs/``); its path."""
    with _lock(entry):
        path = next_script_path(entry)
        (slurm_dir(entry) / "logs").mkdir(parents=True, exist_ok=True)
        write_text(path, text)
        return path


def record_job(entry: Entry, record: dict[str, Any]) -> None:
    """Append one submission to ``jobs.json`` (atomic rewrite under a lock)."""
    with _lock(entry):
        jobs = load_jobs(entry)
        jobs.append(record)
        write_json(jobs_path(entry), jobs)
