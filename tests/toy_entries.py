"""Hand-made cache entries for stage tests: a ``shard`` entry of given frames and K, a ``flow`` entry
of given flow fields on top of it, and the ``segment`` stage run on that flow (no dataset needed)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Mapping

import cv2
import numpy as np
import yaml

from jdof_pipe.cache.entry import FINAL, Entry
from jdof_pipe.data.tarwriter import write_shard
from jdof_pipe.derive import build_entry
from jdof_pipe.manifest import load_manifest
from jdof_pipe.npzio import save_npz
from jdof_pipe.registry import Registry
from jdof_pipe.stage import PartWriter
from stages.segment import STAGE as SEGMENT

PART = "000000"


def make_entry(root: Path, stage: str, key: str, params: dict[str, Any], inputs: Mapping[str, Entry],
               parts: Mapping[str, Callable[[PartWriter], None]], final: Callable[[PartWriter], None] | None = None,
               extra: dict[str, Any] | None = None) -> Entry:
    """A complete entry ``<root>/<stage>/<key>`` whose parts the ``parts`` writers fill, recording ``inputs``."""
    e = Entry(root, stage, key)
    e.create({"params": params, "inputs": {r: {"stage": x.stage, "key": x.key} for r, x in inputs.items()},
              "extra": extra or {}, "code_version": "test", "parts": list(parts), "sharded": True})
    for part, fn in (*parts.items(), (FINAL, final)):
        if fn is not None:
            w = e.start_part(part)
            fn(w)
            e.commit_part(w, 0.0)
    e.mark_complete()
    return e


def textured_frames(h: int, w: int, shifts: tuple[int, int, int] = (-2, 0, 3)) -> list[np.ndarray]:
    """Three ``(h, w, 3)`` uint8 frames of one smooth random texture, shifted right by ``shifts`` px
    (prev, cur, next): the flows to t-1 and t+1 differ."""
    rng = np.random.default_rng(0)
    big = cv2.GaussianBlur(rng.uniform(0, 255, (h, w + 16)).astype(np.float32), (0, 0), 2.0)
    big = cv2.normalize(big, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return [np.repeat(big[:, 8 - s:8 - s + w, None], 3, axis=2) for s in shifts]


def shard_entry(root: Path, Ks: Mapping[str, np.ndarray], size: tuple[int, int], textured: bool = False) -> Entry:
    """A non-synthetic shard entry: one sample per key of ``Ks`` (grey frames of ``size = (w, h)``, or
    :func:`textured_frames`; K (3, 3) as given, meta naming a drive and frame)."""
    w, h = size
    grey = np.full((h, w, 3), 128, np.uint8)
    prev, cur, nxt = textured_frames(h, w) if textured else (grey, grey, grey)
    samples = [(k, prev, cur, nxt, np.asarray(K, np.float32), {"drive": "toy", "frame": i, "side": "l"})
               for i, (k, K) in enumerate(sorted(Ks.items()))]

    def write(pw: PartWriter) -> None:
        write_shard(pw.path(f"shards/{PART}.tar"), samples, image_format="png", atomic=False)

    def final(pw: PartWriter) -> None:
        pw.path("shards.json").write_text(json.dumps([{"path": f"shards/{PART}.tar", "count": len(samples),
                                                        "keys": sorted(Ks)}]))

    return make_entry(root, "shard", "toyshard", {"dataset": "toy", "width": w, "height": h, "stride": 1}, {},
                      {PART: write}, final, extra={"format": "kitti_raw"})


def flow_entry(root: Path, shards: Entry, flows: Mapping[str, Mapping[str, np.ndarray]],
               key: str = "toyflow", rigids: Mapping[str, Mapping[str, np.ndarray]] | None = None) -> Entry:
    """A flow entry on ``shards`` holding ``flows`` (part -> key -> (H, W, 2), stored float16 as the
    stage does; the parts must be the shard entry's) and, when given, ``rigids`` as its rigid flows."""
    def writer(part: str) -> Callable[[PartWriter], None]:
        def write(pw: PartWriter) -> None:
            save_npz(pw.path(f"flow/{part}.npz"), {k: v.astype(np.float16) for k, v in flows[part].items()})
            if rigids is not None:
                save_npz(pw.path(f"rigid/{part}.npz"), {k: v.astype(np.float16) for k, v in rigids[part].items()})
        return write

    return make_entry(root, "flow", key, {"source": "dis"}, {"shards": shards}, {p: writer(p) for p in flows})


def run_segment(folder: Path, flow: Entry, **params: Any) -> Entry:
    """The real segment stage on ``flow`` with ``params`` over its defaults; its complete entry."""
    m = folder / "segment-manifest.yaml"
    m.write_text(yaml.safe_dump({"cache_root": str(flow.root)}))
    registry = Registry({"segment": SEGMENT})
    return build_entry(load_manifest(m, registry), "segment", params, {"flow": flow}, registry=registry)
