"""The library readers the corruption cases aim at, and how a reader reacted to a damaged file.

A reader gets the damaged file's path (and the entry it belongs to) and returns what it read, in a
form that compares equal to the undamaged file's read when the damage did not change the data.
:func:`probe` classifies the reaction: ``named`` (a UserError whose message names the file: the
wanted outcome), ``unnamed`` (a UserError that does not name it), ``identical`` (read back the same
data: the damaged bytes carried none, e.g. tar padding), ``silent`` (read back different data with
no error) or ``crash`` (any other exception: a traceback through the CLI).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

Reader = Callable[[Path, Any], Any]


def read_tar(path: Path, entry: Any) -> Any:
    """``index_shard`` (count from shards.json) then every sample decoded: keys + frame bytes."""
    import json

    from jdof_pipe.data.decode import ShardFiles, decode_sample_numpy, index_shard, read_raw

    rows = json.loads(entry.file("shards.json").read_text())
    count = next(r["count"] for r in rows if entry.file(r["path"]) == path)
    index = index_shard(path, count)
    out = []
    with ShardFiles([str(path)]) as files:
        for i in range(len(index)):
            s = decode_sample_numpy(read_raw(files.fd(0), index, i), index, i)
            out.append((s["key"], s["prev"].tobytes(), s["cur"].tobytes(), s["next"].tobytes(), s["K"].tobytes()))
    return out


def read_npz(path: Path, entry: Any) -> Any:
    from jdof_pipe.npzio import load_npz

    return {k: (v.dtype.str, v.shape, v.tobytes()) for k, v in load_npz(path).items()}


def read_parquet(path: Path, entry: Any) -> Any:
    """The format-level reader: ``jdof_pipe.parquetio.read_table`` without a checksum."""
    from jdof_pipe.parquetio import read_table

    return read_table(path).to_pylist()


def read_gt_index(path: Path, entry: Any) -> Any:
    """The cache reader of an export-gt index part: ``index_rows`` (sha256 from the marker)."""
    from jdof_pipe.evaluation.gt_entry import index_rows

    return index_rows(entry, path.stem)


def read_checkpoint(path: Path, entry: Any) -> Any:
    from jdof_pipe.checkpoint import load_checkpoint

    def flat(obj: Any) -> Any:
        if isinstance(obj, dict):
            return {k: flat(v) for k, v in obj.items()}
        if isinstance(obj, (list, tuple)):
            return [flat(v) for v in obj]
        if hasattr(obj, "numpy"):
            return (str(obj.dtype), tuple(obj.shape), obj.detach().cpu().contiguous().numpy().tobytes())
        return obj

    return flat(load_checkpoint(path))


def probe(reader: Reader, path: Path, entry: Any, original: Any) -> tuple[str, str]:
    """``(kind, detail)``: how ``reader`` reacted to the (damaged) ``path``; see the module doc."""
    from jdof_pipe.errors import UserError

    try:
        data = reader(path, entry)
    except UserError as exc:
        return ("named" if str(path) in str(exc) else "unnamed"), str(exc).splitlines()[0][:200]
    except Exception as exc:  # noqa: BLE001 - classifying exactly this
        return "crash", f"{type(exc).__name__}: {str(exc)[:160]}"
    return ("identical" if data == original else "silent"), "read without error"
