"""Cache keys and file hashes.

``key = sha256(canonical JSON of {stage, version, params, inputs, extra})[:16]`` where ``inputs``
maps each input role to the upstream entry's key and ``extra`` holds what the stage depends on
outside the cache (a dataset root path, a split file's sha256; the manifest seed for a
``seeded`` stage). Change any of them and the key changes; change nothing and it stays.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Mapping

KEY_LEN = 16


def canonical_json(obj: Any) -> str:
    """JSON with sorted keys and no whitespace: equal values give equal strings."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def cache_key(
    stage: str,
    version: str,
    params: Mapping[str, Any],
    inputs: Mapping[str, str],
    extra: Mapping[str, Any] | None = None,
) -> str:
    blob = canonical_json(
        {"stage": stage, "version": version, "params": dict(params), "inputs": dict(inputs), "extra": dict(extra or {})}
    )
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()[:KEY_LEN]


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()
