"""Case 5: unsafe sample keys never become paths; nothing on a load path unpickles; YAML is safe.

* ``keys-sanitize``: ``sanitize_key`` and the shard writer's ``validate_key`` reject keys with
  ``..``, separators, absolute paths, dots, NUL, empty or over-long ones (and accept a real key);
* ``keys-shard-writer``: ``ShardWriter.add`` with such keys raises before writing a member: the tar
  holds only the good sample and nothing appears outside the writer's folder;
* ``keys-show-sample``: ``jdof-pipe cache show-sample KEY`` exits 2 with one line for each bad key;
* ``split-path``: a split line whose folder climbs out of the dataset root is exit 2 naming the line;
* ``pickle-npz`` / ``pickle-checkpoint``: an npz holding a pickled object and a checkpoint holding
  one whose unpickling would create a file: both readers raise a UserError and no file appears;
* ``yaml-tag``: a manifest with a ``!!python/object/apply`` tag is exit 2 and nothing runs;
* ``scan``: :mod:`reliability.scan` over the source tree finds no unsafe load call.
"""

from __future__ import annotations

import io
import random
import shutil
import tarfile
import zipfile
from pathlib import Path

import numpy as np

from reliability.badinput import DRIVE, Site
from reliability.record import Result
from reliability.scan import scan_tree
from reliability.world import ROOT, World, cli, one_line_error

BAD_KEYS = ("..", "../etc/passwd", "a/../../b", "/etc/passwd", "a/b", "a\\b", ".hidden", "a.b", "", "k\x00",
            "x" * 81, "C:\\x")
GOOD_KEY = "2000_01_01_drive_0001_sync_0000000001_l"


class Touch:
    """Unpickling this calls ``Path(marker).touch()``: the file appearing would prove pickle ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # noqa: ANN204 - the pickle protocol
        return (Path.touch, (Path(self.marker),))


def _rejects(fn, key: str) -> bool:
    from jdof_pipe.errors import UserError

    try:
        fn(key)
    except UserError:
        return True
    return False


def keys_sanitize() -> Result:
    from jdof_pipe.data.shardfmt import validate_key
    from jdof_pipe.data.triplet import sanitize_key

    missed = [k for k in BAD_KEYS for fn in (sanitize_key, validate_key) if not _rejects(fn, k)]
    good = not _rejects(sanitize_key, GOOD_KEY) and not _rejects(validate_key, GOOD_KEY)
    return Result("security-keys-sanitize", "security", f"sanitize_key and validate_key on {len(BAD_KEYS)} bad keys "
                  f"({', '.join(repr(k) for k in BAD_KEYS[:6])}, ...) and one real key",
                  "every bad key a UserError; the real key accepted",
                  f"accepted bad keys: {missed or 'none'}; real key accepted: {good}", not missed and good)


def keys_shard_writer(folder: Path) -> Result:
    from jdof_pipe.data.shardfmt import TripletSample
    from jdof_pipe.data.tarwriter import ShardWriter
    from jdof_pipe.errors import UserError

    shutil.rmtree(folder, ignore_errors=True)
    (folder / "w").mkdir(parents=True)
    img = np.zeros((8, 8, 3), np.uint8)
    sample = lambda key: TripletSample(key, img, img, img, np.eye(3), {})  # noqa: E731
    raised = 0
    with ShardWriter(folder / "w" / "s.tar") as w:
        for key in BAD_KEYS:
            try:
                w.add(sample(key))
            except UserError:
                raised += 1
        w.add(sample(GOOD_KEY))
    with tarfile.open(folder / "w" / "s.tar") as tf:
        names = tf.getnames()
    outside = sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.parent != folder / "w" and p.is_file())
    only_good = all(n.startswith(GOOD_KEY + ".") for n in names) and len(names) == 5
    ok = raised == len(BAD_KEYS) and only_good and not outside
    return Result("security-keys-shard-writer", "security", f"ShardWriter.add with the {len(BAD_KEYS)} bad keys, "
                  "then one good sample", "each bad key raises before a member is written; only the good sample's "
                  "5 members in the tar; no file outside", f"{raised} raised; tar members: {len(names)} "
                  f"({'all the good key' if all(n.startswith(GOOD_KEY) for n in names) else names[:6]}); files "
                  f"outside: {outside or 'none'}", ok)


def keys_show_sample(world: World) -> Result:
    keys = ("../../etc/passwd", "/etc/passwd", "a/b", "..")
    out = []
    ok = True
    for key in keys:
        res = cli("cache", "show-sample", key, "-m", str(world.manifest), "--cache-root", str(world.base), "--out",
                  str(world.folder / "security" / "x.png"))
        one, _ = one_line_error(res)
        good = one and "unsafe sample key" in res.stderr
        ok &= good
        out.append(f"{key!r}: exit {res.returncode}{'' if good else ' ' + res.stderr.strip()[-160:]}")
    ok &= not (world.folder / "security" / "x.png").exists()
    return Result("security-keys-show-sample", "security", "`cache show-sample KEY` with keys "
                  + ", ".join(repr(k) for k in keys), "exit 2, one `unsafe sample key` line each; no file written",
                  "; ".join(out), ok)


def split_path(world: World) -> Result:
    site = Site(world.folder / "security" / "split-path", world, random.Random(0))
    shutil.rmtree(site.folder, ignore_errors=True)
    site.folder.mkdir(parents=True)
    root = site.kitti()
    m = site.shard_manifest(root, [f"{DRIVE} 1 l", "../../../etc 1 l"])
    res = cli(*site.run_shard(m))
    ok, text = one_line_error(res)
    ok = ok and f"{site.folder / 'split.txt'}:2" in res.stderr
    return Result("security-split-path", "security", "`run shard` with a split line whose folder is `../../../etc`",
                  "exit 2, one line naming the split file and line", text, ok)


def pickle_payloads(folder: Path) -> list[Result]:
    import torch

    from jdof_pipe.checkpoint import load_checkpoint
    from jdof_pipe.errors import UserError
    from jdof_pipe.npzio import load_npz

    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    rows = []
    npz, marker = folder / "evil.npz", folder / "pwned-npz"
    buf = io.BytesIO()
    np.save(buf, np.array([Touch(marker)], dtype=object), allow_pickle=True)
    with zipfile.ZipFile(npz, "w") as zf:
        zf.writestr("x.npy", buf.getvalue())
    ckpt, marker2 = folder / "evil.pt", folder / "pwned-pt"
    torch.save({"kind": "flownet", "format": 1, "payload": Touch(marker2)}, ckpt)
    probe = folder / "control"
    fn, args = Touch(probe).__reduce__()
    fn(*args)  # what unpickling would do: proves the payload is live (without unpickling anything here)
    live = probe.exists()
    for case, path, mark, reader, name in (("pickle-npz", npz, marker, load_npz, "load_npz"),
                                            ("pickle-checkpoint", ckpt, marker2, load_checkpoint, "load_checkpoint")):
        try:
            reader(path)
            outcome = "loaded"
        except UserError as exc:
            outcome = f"UserError: {str(exc)[:140]}"
        except Exception as exc:  # noqa: BLE001
            outcome = f"{type(exc).__name__}: {str(exc)[:140]}"
        ok = live and outcome.startswith("UserError") and str(path) in outcome and not mark.exists()
        rows.append(Result(f"security-{case}", "security", f"{name} on a file whose unpickling would create "
                           f"`{mark.name}`", "a UserError naming the file; the marker file never appears",
                           f"{outcome}; marker exists: {mark.exists()} (control: the payload's reduce creates "
                           f"its file: {live})", ok))
    return rows


def yaml_tag(world: World) -> Result:
    folder = world.folder / "security" / "yaml"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    marker = folder / "pwned-yaml"
    m = folder / "m.yaml"
    path_obj = f"!!python/object/apply:pathlib.Path [{str(marker)!r}]"
    m.write_text(f"name: !!python/object/apply:pathlib.Path.touch [{path_obj}]\n")
    res = cli("validate", str(m))
    ok, text = one_line_error(res)
    ok = ok and str(m) in res.stderr and not marker.exists()
    return Result("security-yaml-tag", "security", "`validate` a manifest with a `!!python/object/apply` tag that "
                  "would create a file", "exit 2 naming the manifest; the file never appears",
                  f"{text}; marker exists: {marker.exists()}", ok)


def source_scan() -> Result:
    findings, n = scan_tree(ROOT)
    return Result("security-scan", "security", f"syntax-tree scan of {n} Python files for torch.load without "
                  "weights_only=True, np.load without allow_pickle=False, yaml.load/unsafe/full_load, pickle-family "
                  "loads", "no finding", "; ".join(map(str, findings)) or "no finding", not findings)


def security_cases(world: World) -> list[Result]:
    folder = world.folder / "security"
    return [keys_sanitize(), keys_shard_writer(folder / "writer"), keys_show_sample(world), split_path(world),
            *pickle_payloads(folder / "pickle"), yaml_tag(world), source_scan()]
