"""Compare two cache entries' committed outputs (the part markers' sha256 maps, ``Entry.files()``).

The trainer's ``metrics.csv`` and ``summary.json`` carry wall-clock throughput (``samples_per_s``,
``data_wait``) that differs between any two runs; for those two files the digest is taken over the
content with the timing fields removed, so everything else (losses, learning rates) must still be
bit-identical. TensorBoard event files (``tb/``) are compared by their scalars (timing ones left out)
and images, by tag and step. Its ``checkpoint.pt`` is compared by content without the saved RNG states (``rng``):
weights, optimiser and scheduler states and the run state must be bit-identical (the issue's
criterion for train: "weights equal in deterministic mode"); :func:`raw_differences` still reports
when the file's bytes differ.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
from pathlib import Path
from typing import Any

TIMING_FIELDS = ("samples_per_s", "data_wait")


def _drop_timing(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _drop_timing(v) for k, v in obj.items() if k not in TIMING_FIELDS}
    if isinstance(obj, list):
        return [_drop_timing(v) for v in obj]
    return obj


def _normalised(path: Path) -> bytes:
    if path.name == "summary.json":
        return json.dumps(_drop_timing(json.loads(path.read_text())), sort_keys=True).encode()
    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    return json.dumps([_drop_timing(r) for r in rows]).encode()


def _feed(h: Any, obj: Any) -> None:
    """Hash a loaded checkpoint's structure and values (tensors by dtype, shape and bytes)."""
    if isinstance(obj, dict):
        for k in sorted(obj, key=str):
            h.update(f"<{k}>".encode())
            _feed(h, obj[k])
    elif isinstance(obj, (list, tuple)):
        h.update(f"[{len(obj)}]".encode())
        for v in obj:
            _feed(h, v)
    elif hasattr(obj, "detach"):
        t = obj.detach().cpu().contiguous()
        h.update(f"{t.dtype}{tuple(t.shape)}".encode())
        h.update(t.numpy().tobytes() if t.dtype != _bf16() else t.float().numpy().tobytes())
    else:
        h.update(repr(obj).encode())


def _bf16() -> Any:
    import torch

    return torch.bfloat16


def _checkpoint_digest(path: Path, drop: tuple[str, ...] = ("rng",)) -> str:
    from jdof_pipe.checkpoint import load_checkpoint

    ck = load_checkpoint(path)
    h = hashlib.sha256()
    _feed(h, {k: v for k, v in ck.items() if k not in drop})
    return h.hexdigest()


def comparable(entry: Any) -> dict[str, str]:
    """``{rel: digest}`` of a complete entry; normalised for the trainer's logs and checkpoint."""
    out = dict(entry.files())
    if entry.stage == "train":
        for rel in ("metrics.csv", "summary.json"):
            if rel in out:
                out[rel] = "norm:" + hashlib.sha256(_normalised(entry.file(rel))).hexdigest()
        if "checkpoint.pt" in out:
            out["checkpoint.pt"] = "norm:" + _checkpoint_digest(entry.file("checkpoint.pt"))
    events = [rel for rel in out if rel.startswith("tb/")]
    if events:  # file names hold time, host and pid, each event its wall time: compare what they say
        for rel in events:
            del out[rel]
        out["tb/"] = "norm:" + hashlib.sha256("".join(events_digest(entry.file(r)) for r in sorted(events))
                                              .encode()).hexdigest()
    return out


def events_digest(path: Path) -> str:
    """sha256 over a TensorBoard event file's scalars (but the timing ones) and images, by tag and step
    (the wall times in every event and the file's name differ between any two runs)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(path), size_guidance={"scalars": 0, "images": 0})
    acc.Reload()
    h = hashlib.sha256()
    tags = acc.Tags()
    for tag in sorted(t for t in tags["scalars"] if t.rsplit("/", 1)[-1] not in TIMING_FIELDS):
        h.update(json.dumps([tag, [[e.step, e.value] for e in acc.Scalars(tag)]]).encode())
    for tag in sorted(tags["images"]):
        for e in acc.Images(tag):
            h.update(f"{tag}:{e.step}:".encode() + e.encoded_image_string)
    return h.hexdigest()


def raw_differences(a: Any, b: Any) -> list[str]:
    """Files whose bytes differ between two entries (no normalisation)."""
    return differences(dict(a.files()), dict(b.files()))


def differences(a: dict[str, str], b: dict[str, str]) -> list[str]:
    """Names of files missing on one side or with different digests (sorted)."""
    return sorted(rel for rel in set(a) | set(b) if a.get(rel) != b.get(rel))
