"""The fault-injection suite (``python -m reliability --quick``) passes every case, and the pieces it
relies on can fail: the cache invariant check, the unsafe-load scan, the timing-normalised output
comparison and the table writer. Plus the library fixes the suite led to (disk-full and unwritable
cache root as one-line UserErrors, stale staging folders removed on completion, readers that name
the damaged file)."""

from __future__ import annotations

import dataclasses
import errno
import hashlib
import io
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml

from jdof_pipe.cache.entry import Entry
from jdof_pipe.errors import UserError
from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from reliability.compare import comparable, differences
from reliability.record import Result, derive_seed
from reliability.scan import scan_file, scan_tree
from reliability.table import render
from reliability.watch import entry_problems
from tests.toy_stages import COUNT, TOTAL

ROOT = Path(__file__).resolve().parents[1]


def _quiet(_: str) -> None:
    pass


def test_quick_suite_passes_every_case(tmp_path: Path) -> None:
    out, js = tmp_path / "r.md", tmp_path / "r.json"
    res = subprocess.run([sys.executable, "-m", "reliability", "--quick", "--out", str(out), "--json", str(js),
                          "--work", str(tmp_path / "work")], capture_output=True, text=True, cwd=ROOT, timeout=600)
    rows = json.loads(js.read_text())["rows"]
    failed = [f"{r['case']}: {r['observed']}" for r in rows if r["status"] == "FAIL"]
    assert res.returncode == 0 and not failed, "\n".join(failed) or res.stderr[-3000:]
    groups = {r["group"] for r in rows}
    assert groups == {"kill", "corrupt", "input", "concurrency", "security"}
    killed = {r["case"].rsplit("-", 1)[0] for r in rows if r["case"].startswith("kill-") and r["seed"] is not None}
    assert killed == {"kill-shard", "kill-flow", "kill-segment", "kill-evaluate-depth"}
    signalled = {r["case"] for r in rows if r["case"].startswith(("sigint-", "sigterm-"))}
    assert signalled == {"sigint-shard", "sigterm-segment"}  # the full suite sends both signals to both stages
    cases = {r["case"] for r in rows}  # issue #19: hostile input, integrity of what a stage reads, relocation
    assert {"input-yaml-alias-bomb", "input-yaml-duplicate-key", "input-velodyne-zero-byte", "input-all-frames-bad",
            "input-split-some-missing", "corrupt-meta-unreadable", "corrupt-input-flip", "corrupt-stale-downstream",
            "corrupt-relocated"} <= cases
    assert all(r["seed"] is not None for r in rows if r["case"].startswith(("kill-", "corrupt-", "sweep-")))
    text = out.read_text()
    passed = sum(r["status"] == "pass" for r in rows)
    assert f"| cases | {len(rows)}: {passed} pass, 0 fail" in text and "| mode | quick |" in text


def _entry_with_part(root: Path) -> Entry:
    entry = Entry(root, "toy", "k")
    writer = entry.start_part("p0")
    writer.path("a.txt").write_text("alpha")
    entry.create({"parts": ["p0", "p1"]})
    entry.commit_part(writer, 0.0)
    return entry


def test_invariant_check_sees_each_violation(tmp_path: Path) -> None:
    entry = _entry_with_part(tmp_path)
    assert entry_problems(entry.path) == ([], 1, False)
    entry.file("a.txt").write_text("alphA")
    assert entry_problems(entry.path)[0] == ["p0.json: a.txt checksum mismatch"]
    entry.file("a.txt").unlink()
    assert entry_problems(entry.path)[0] == ["p0.json: a.txt missing"]
    entry.file("a.txt").write_text("alpha")
    meta = json.loads(entry.meta_path.read_text())
    entry.meta_path.write_text(json.dumps(dict(meta, status="complete")))
    problems, _, complete = entry_problems(entry.path)
    assert complete and problems == ["meta says complete but parts ['p1'] have no marker"]
    entry.marker_path("p0").write_text("{not json")
    assert entry_problems(entry.path)[0][0] == "p0.json: unreadable marker (JSONDecodeError)"


def test_scan_flags_unsafe_loads_only(tmp_path: Path) -> None:
    src = tmp_path / "m.py"
    src.write_text(
        "import numpy as np\nimport torch\nimport yaml\nimport pickle as pk\nfrom torch import load\n"
        "np.load('a')\n"                                   # 6: no allow_pickle=False
        "np.load('a', allow_pickle=False)\n"               # ok
        "torch.load('b',\n    map_location='cpu')\n"      # 8: no weights_only
        "torch.load('b', weights_only=True)\n"             # ok
        "load('c')\n"                                      # 11: the aliased torch.load
        "yaml.load(s)\n"                                   # 12
        "yaml.load(s, Loader=yaml.SafeLoader)\n"           # ok
        "yaml.safe_load(s)\n"                              # ok
        "pk.loads(b'')\n"                                  # 15
        "np.save('d', x, allow_pickle=True)\n"             # ok: a writer
        "yaml.full_load(s)\n")                             # 17
    found = scan_file(src, tmp_path)
    assert [f.line for f in found] == [6, 8, 11, 12, 15, 17]
    assert found[2].call == "torch.load" and "weights_only" in found[2].problem


def test_source_tree_has_no_unsafe_load() -> None:
    findings, n = scan_tree(ROOT)
    assert n > 100 and not findings, "\n".join(map(str, findings))


def test_comparison_ignores_only_training_throughput(tmp_path: Path) -> None:
    def train_entry(name: str, rate: float, loss: float) -> Entry:
        e = Entry(tmp_path / name, "train", "k")
        w = e.start_part("model")
        w.path("metrics.csv").write_text(f"step,total,samples_per_s,data_wait\n1,{loss},{rate},0.01\n")
        w.path("summary.json").write_text(json.dumps({"final_epoch": {"total": loss, "samples_per_s": rate}}))
        e.create({"parts": ["model"]})
        e.commit_part(w, 0.0)
        return e

    a, b, c = train_entry("a", 1.0, 0.5), train_entry("b", 7.0, 0.5), train_entry("c", 1.0, 0.6)
    assert a.files() != b.files()  # raw bytes differ by the throughput ...
    assert differences(comparable(a), comparable(b)) == []  # ... which is all that differs
    assert differences(comparable(a), comparable(c)) == ["metrics.csv", "summary.json"]


def test_table_writer_escapes_and_counts() -> None:
    rows = [Result("a-1", "kill", "did x | y", "ok", "fine", True, 5),
            Result("b-1", "security", "did z", "ok", "bad\nthing", False),
            Result("c-1", "input", "did w", "ok", "skipped: no mount", None)]
    facts = {"mode": "quick", "machine": "m", "date": "d", "commit": "c", "base_seed": 1, "seconds": 2.0,
             "command": "python -m reliability --quick"}
    text = render(rows, facts)
    assert "| `a-1` | did x \\| y | 5 | ok | fine | pass |" in text
    assert "| `b-1` | did z | - | ok | bad thing | **FAIL** |" in text
    assert "| cases | 3: 1 pass, 1 fail, 1 skipped |" in text
    assert derive_seed(1, "kill", 0) == derive_seed(1, "kill", 0) != derive_seed(2, "kill", 0)


def _manifest(tmp_path: Path, cache: str | Path = "cache") -> tuple[object, Registry]:
    m = tmp_path / "m.yaml"
    m.write_text(yaml.safe_dump({"cache_root": str(cache), "stages": {"count": {"params": {"n": 3}}}}))
    reg = Registry({"count": COUNT, "total": TOTAL})
    return load_manifest(m, reg), reg


def test_disk_full_is_one_user_error_naming_the_part(tmp_path: Path) -> None:
    def full(ctx, part, w):
        if part == "001":
            w.path(f"numbers/{part}.json").write_text("partial")
            raise OSError(errno.ENOSPC, "No space left on device")
        COUNT.run_part(ctx, part, w)

    man, _ = _manifest(tmp_path)
    reg = Registry({"count": dataclasses.replace(COUNT, run_part=full), "total": TOTAL})
    with pytest.raises(UserError, match="stage count part 001: No space left on device"):
        run(man, reg, ["count"], workers=1, echo=_quiet)
    entry = resolve(man, reg)["count"].entry
    assert entry.done_parts() == {"000"} and not any((entry.path / ".staging").iterdir())

    def denied(ctx, part, w):
        raise PermissionError(errno.EACCES, "Permission denied")

    with pytest.raises(PermissionError):  # any other OS error is not translated (it stays a traceback)
        run(man, Registry({"count": dataclasses.replace(COUNT, run_part=denied), "total": TOTAL}), ["count"],
            workers=1, echo=_quiet)


def test_cache_root_below_a_file_is_a_user_error(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("x")
    man, reg = _manifest(tmp_path, tmp_path / "f" / "cache")
    with pytest.raises(UserError, match=f"{tmp_path / 'f' / 'cache'}: cache root is not writable"):
        run(man, reg, ["count"], workers=1, echo=_quiet)


def test_completion_removes_staging_left_by_a_kill(tmp_path: Path) -> None:
    man, reg = _manifest(tmp_path)
    run(man, reg, ["count"], workers=1, echo=_quiet)
    entry = resolve(man, reg)["count"].entry
    meta = json.loads(entry.meta_path.read_text())
    entry.meta_path.write_text(json.dumps(dict(meta, status="partial")))
    stale = entry.path / ".staging" / "001.4242.deadbeef"  # killed after 001's marker, before its cleanup
    (stale / "numbers").mkdir(parents=True)
    (stale / "numbers" / "001.json").write_text("{}")
    run(man, reg, ["count"], workers=1, echo=_quiet)
    assert entry.is_complete() and not any((entry.path / ".staging").iterdir())


def test_readers_name_damaged_files(tmp_path: Path) -> None:
    from jdof_pipe.checkpoint import load_checkpoint, save_checkpoint
    from jdof_pipe.npzio import load_npz, save_npz
    from jdof_pipe.parquetio import read_table

    import torch

    ck = tmp_path / "c.pt"
    save_checkpoint(ck, "flownet", {"w": torch.arange(4096, dtype=torch.float32)})
    data = bytearray(ck.read_bytes())
    with zipfile.ZipFile(io.BytesIO(bytes(data))) as zf:  # flip a byte inside the tensor's data
        info = next(i for i in zf.infolist() if i.filename.endswith("/data/0"))
    data[info.header_offset + 30 + len(info.filename) + len(info.extra) + 100] ^= 0x10
    ck.write_bytes(bytes(data))
    with pytest.raises(UserError, match=f"{ck}: corrupt checkpoint \\(CRC-32 mismatch"):
        load_checkpoint(ck)  # torch.load alone would return the wrong weight

    npz = tmp_path / "a.npz"
    save_npz(npz, {"a": np.arange(300, dtype=np.float32)})
    raw = bytearray(npz.read_bytes())
    raw[60] ^= 0xFF  # inside the deflated stream: zlib.error, which numpy does not wrap
    npz.write_bytes(bytes(raw))
    with pytest.raises(UserError, match=str(npz)):
        load_npz(npz)

    pqf = tmp_path / "t.parquet"
    pq.write_table(pa.table({"s": ["abc" * 5]}), pqf, compression="none")
    good = pqf.read_bytes()
    digest = hashlib.sha256(good).hexdigest()
    at = good.index(b"abcabc")
    pqf.write_bytes(good[:at] + b"\xfe" + good[at + 1:])  # invalid UTF-8 in a string value
    with pytest.raises(UserError, match=str(pqf)):
        read_table(pqf)  # pyarrow reads it; to_pylist would raise UnicodeDecodeError
    pqf.write_bytes(good[:at] + b"x" + good[at + 1:])  # a valid but different value: only the hash knows
    assert read_table(pqf).column("s")[0].as_py().startswith("xbc")
    with pytest.raises(UserError, match="checksum mismatch"):
        read_table(pqf, sha256=digest)
