"""A flow entry's files, the one owner of their paths (written by ``stages/flow.py``; read by the
segment stage, the trainer's cached-flow join, ``cache show-sample`` and the rigid-mask reader)::

    flow/<part>.npz    {sample key: (H, W, 2) float16 flow t -> t+1, px of the shard's working size}
    rigid/<part>.npz   the same for the rigid flow of a checkpoint's depth + pose (``rigid: true``)
    back/<part>.npz    with ``backward: true``: the flow t -> t-1 of the same source
    rigid_back/<part>.npz  with ``backward: true``: the rigid flow t -> t-1
    valid/<part>.npz   with ``fb_check: true``: {sample key: (H, W) uint8}, 1 where the flow t -> t+1
                       passes the forward-backward check against the flow t+1 -> t and lands in the image
    stats/<part>.json  {samples, mean_magnitude_px, ...}
    summary.json       the whole entry (finalize)
"""

from __future__ import annotations

import numpy as np

from jdof_pipe.cache.entry import Entry
from jdof_pipe.npzio import load_npz


def flow_file(part: str, rigid: bool = False, backward: bool = False) -> str:
    """The entry-relative path of one part's flows (or rigid flows), t -> t+1 or (``backward``) t -> t-1."""
    folder = ("rigid" if rigid else "flow") if not backward else ("rigid_back" if rigid else "back")
    return f"{folder}/{part}.npz"


def stats_file(part: str) -> str:
    return f"stats/{part}.json"


def load_flows(flow: Entry, part: str, rigid: bool = False, backward: bool = False) -> dict[str, np.ndarray]:
    """``{sample key: (H, W, 2) float16}`` of one part."""
    return load_npz(flow.file(flow_file(part, rigid, backward)))


def _param(flow: Entry, name: str) -> bool:
    """Whether the entry's recorded params set ``name`` (entries older than the param have none)."""
    return bool(((flow.meta() or {}).get("params") or {}).get(name))


def has_backward(flow: Entry) -> bool:
    """Whether the entry holds the flows t -> t-1 (``back/``, ``rigid_back/``): ``backward: true``."""
    return _param(flow, "backward")


def valid_file(part: str) -> str:
    """The entry-relative path of one part's flow-validity masks (``fb_check: true``)."""
    return f"valid/{part}.npz"


def has_valid(flow: Entry) -> bool:
    """Whether the entry holds validity masks (``valid/``): ``fb_check: true``."""
    return _param(flow, "fb_check")


def valid_files(flow: Entry) -> list:
    """Every part's validity-mask file, in part order."""
    return [flow.file(valid_file(p)) for p in flow.parts()]


def flow_files(flow: Entry) -> list:
    """Every part's flow file, in part order."""
    return [flow.file(flow_file(p)) for p in flow.parts()]
