"""Object storage (issue 21 items 1-2): a cache and a dataset on a real S3 endpoint (moto's server),
run through the same code as a local one, give the same bytes; a kill -9 on the store resumes to the
same result; the store is the truth for what is complete."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.storage import filesystem
from tests.helpers import REG as TRAIN_REG
from tests.helpers import ROOT, UPSTREAM, cli_env, quiet
from tests.toy_stages import COUNT, TOTAL

TOY = Registry({"count": COUNT, "total": TOTAL})


def _toy(tmp_path: Path, cache: str, name: str = "m.yaml"):
    m = tmp_path / name
    m.write_text(yaml.safe_dump({"cache_root": cache, "stages": {"count": {"params": {"n": 4}}, "total": {}}}))
    return load_manifest(m, TOY)


def _store_files(url: str) -> dict[str, bytes]:
    fs, base = filesystem(url)
    return {p[len(base) + 1:]: fs.cat_file(p) for p in fs.find(base)}


def test_toy_run_on_store_commits_there_and_store_is_the_truth(s3_env, tmp_path: Path) -> None:
    url = s3_env.bucket() + "/cache"
    man = _toy(tmp_path, url)
    assert man.cache_url == url and man.cache_root.is_relative_to(Path(os.environ["JDOF_MIRROR"]))
    reps = run(man, TOY, workers=1, echo=quiet)
    assert [len(r.built) for r in reps] == [4, 1]
    store = _store_files(url)
    key = resolve(man, TOY)["count"].key
    assert {f"count/{key}/parts/{p:03d}.json" for p in range(4)} <= set(store)
    local = _toy(tmp_path, str(tmp_path / "local"), "l.yaml")
    run(local, TOY, workers=1, echo=quiet)
    lentry = resolve(local, TOY)["total"].entry
    assert store[f"total/{lentry.key}/total.json"] == lentry.file("total.json").read_bytes()
    # a fresh mirror (another machine) sees the store's state: nothing to build
    os.environ["JDOF_MIRROR"] = str(tmp_path / "mirror2")
    again = run(_toy(tmp_path, url), TOY, workers=1, echo=quiet)
    assert [len(r.built) for r in again] == [0, 0] and all(r.complete for r in again)
    # a part marker only the mirror has (its upload was interrupted) is not complete: rebuilt
    fs, base = filesystem(url)
    fs.rm_file(f"{base}/count/{key}/parts/002.json")
    meta = json.loads(fs.cat_file(f"{base}/count/{key}/meta.json"))
    fs.pipe_file(f"{base}/count/{key}/meta.json", json.dumps(dict(meta, status="partial")).encode())
    rep = run(_toy(tmp_path, url), TOY, ["count"], workers=1, echo=quiet)[0]
    assert rep.built == ["002"] and rep.complete


def test_unreachable_store_is_one_line_exit_2(tmp_path: Path) -> None:
    m = tmp_path / "m.yaml"
    m.write_text(yaml.safe_dump({"stages": {"synth": {}}}))
    env = {**cli_env(), "AWS_ENDPOINT_URL": "http://127.0.0.1:9", "AWS_ACCESS_KEY_ID": "x",
           "AWS_SECRET_ACCESS_KEY": "x", "AWS_MAX_ATTEMPTS": "1", "JDOF_MIRROR": str(tmp_path / "mirror")}
    res = subprocess.run([sys.executable, "-m", "jdof_pipe.cli.main", "run", "synth", "-m", str(m),
                          "--cache-root", "s3://nowhere/cache"], env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr and "s3://nowhere/cache" in res.stderr and "object storage" in res.stderr


@pytest.fixture(scope="module")
def kitti_world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny synthetic KITTI raw root on disk (the synth stage's files, no cache metadata)."""
    import shutil

    tmp = tmp_path_factory.mktemp("world")
    m = tmp / "m.yaml"
    m.write_text(yaml.safe_dump({"seed": 5, "cache_root": "cache", "stages": {"synth": UPSTREAM["synth"]}}))
    man = load_manifest(m, TRAIN_REG)
    run(man, TRAIN_REG, ["synth"], workers=1, echo=quiet)
    dst = tmp / "kitti"
    shutil.copytree(resolve(man, TRAIN_REG)["synth"].entry.path, dst,
                    ignore=shutil.ignore_patterns("parts", "meta.json", ".locks", ".staging"))
    return dst


def _pipeline(tmp_path: Path, name: str, root: str, cache: str, split: Path) -> Path:
    m = tmp_path / f"{name}.yaml"
    m.write_text(yaml.safe_dump({
        "seed": 5, "cache_root": cache, "datasets": {"k": {"format": "kitti_raw", "root": root}},
        "splits": {"train": str(split)},
        "stages": {"shard": {"params": {"dataset": "k", "split": "train", "width": 96, "height": 32,
                                        "samples_per_shard": 1}},
                   "flow": UPSTREAM["flow"], "segment": UPSTREAM["segment"]}}))
    return m


def _cli(*args: str, env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "jdof_pipe.cli.main", *args], env=env, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def test_pipeline_on_store_same_bytes_and_kill9_resumes(s3_env, kitti_world: Path, tmp_path: Path) -> None:
    """Dataset and cache on the server: the same shard bytes and regions table as a local run; a
    kill -9 during the flow stage on the store, then a rerun, gives the same result again."""
    split = kitti_world / "splits/demo/train_files.txt"
    bucket = s3_env.bucket()
    fs, base = filesystem(bucket)
    fs.put(str(kitti_world), f"{base}/kitti", recursive=True)
    local = _pipeline(tmp_path, "local", str(kitti_world), str(tmp_path / "cache"), split)
    remote = _pipeline(tmp_path, "remote", f"{bucket}/kitti", f"{bucket}/cache", split)
    env = {**cli_env(), **s3_env.env(), "JDOF_MIRROR": str(tmp_path / "mirror")}

    man_l = load_manifest(local, TRAIN_REG)
    run(man_l, TRAIN_REG, workers=1, echo=quiet)
    nodes_l = resolve(man_l, TRAIN_REG)

    # kill -9 the remote run once the flow stage has committed its first part
    man_r = load_manifest(remote, TRAIN_REG)
    flow_dir = resolve(man_r, TRAIN_REG)["flow"].entry.path
    proc = _cli("run", "segment", "-m", str(remote), "--workers", "1", env=env)
    deadline = time.monotonic() + 240
    while proc.poll() is None and time.monotonic() < deadline:
        if len(list((flow_dir / "parts").glob("*.json"))) >= 1:
            os.killpg(proc.pid, signal.SIGKILL)
            break
        time.sleep(0.005)
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL, "the run ended before the kill: no resume was tested"
    nodes_r = resolve(load_manifest(remote, TRAIN_REG), TRAIN_REG)
    assert not nodes_r["flow"].entry.is_complete()

    proc = _cli("run", "segment", "-m", str(remote), "--workers", "2", env=env)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err

    for stage in ("shard", "flow", "segment"):
        el, key_r = nodes_l[stage].entry, nodes_r[stage].key
        assert key_r != el.key  # the dataset's location is in the key
        store = {rel: fs.cat_file(f"{base}/cache/{stage}/{key_r}/{rel}") for rel in el.files()}
        local_files = {rel: el.file(rel).read_bytes() for rel in el.files()}
        if stage == "segment":  # its rows name the flow entry they came from: the keys differ
            for rel in [r for r in store if r.endswith(".parquet")]:
                a, b = pq.read_table(io.BytesIO(store.pop(rel))), pq.read_table(io.BytesIO(local_files.pop(rel)))
                assert set(a.column("flow_entry").to_pylist()) == {nodes_r["flow"].key}
                assert a.drop(["flow_entry"]).equals(b.drop(["flow_entry"])) and a.num_rows == b.num_rows, rel
        assert store == local_files, stage
        assert json.loads(fs.cat_file(f"{base}/cache/{stage}/{key_r}/meta.json"))["status"] == "complete"
    assert [r for r in nodes_l["shard"].entry.files() if r.endswith(".tar")], "no shard tars compared"
    assert "regions.parquet" in nodes_l["segment"].entry.files()


def test_train_streams_shards_from_store_and_matches_local(s3_env, tmp_path: Path, stage_nets: dict) -> None:
    """A train run on a remote cache reads the shard tars from the store (the mirror never holds
    them), commits its refreshes there, and its weights equal a local run's byte for byte."""
    def manifest(name: str, cache: str) -> Path:
        m = tmp_path / f"{name}.yaml"
        m.write_text(yaml.safe_dump({
            "cache_root": cache, "seed": 3, "deterministic": True, "datasets": {"synthetic": {"format": "synth"}},
            "stages": {**UPSTREAM, "train": {"params": {"epochs": 2, "batch_size": 2, "refresh_every": 1,
                                                        "num_workers": 0, "device": "cpu", "models": stage_nets}}}}))
        return m

    local = load_manifest(manifest("local", str(tmp_path / "cache")), TRAIN_REG)
    url = s3_env.bucket() + "/cache"
    remote = load_manifest(manifest("remote", url), TRAIN_REG)
    run(local, TRAIN_REG, workers=1, echo=quiet)
    run(remote, TRAIN_REG, ["segment"], workers=1, echo=quiet)
    nodes_r = resolve(remote, TRAIN_REG)
    shard_mirror = nodes_r["shard"].entry
    tars = [r for r in shard_mirror.files() if r.endswith(".tar")]
    for rel in tars:  # as on a machine that did not build the shards
        shard_mirror.file(rel).unlink()
    run(remote, TRAIN_REG, ["train"], workers=1, echo=quiet)
    assert tars and not any(shard_mirror.file(r).exists() for r in tars)
    nodes_l = resolve(local, TRAIN_REG)
    assert nodes_l["train"].key == nodes_r["train"].key
    fs, base = filesystem(url)
    key = nodes_r["train"].key
    for rel in ("checkpoint.pt", "flownet.pt"):
        assert fs.cat_file(f"{base}/train/{key}/{rel}") == nodes_l["train"].entry.file(rel).read_bytes(), rel
    produced = json.loads(fs.cat_file(f"{base}/train/{key}/meta.json"))["summary"]["produces"]
    assert produced and all(fs.exists(f"{base}/{s}/{k}/meta.json") for s, k in produced)
    # `results` on another machine reads the summaries from the store
    from click.testing import CliRunner

    from jdof_pipe.cli.main import cli

    os.environ["JDOF_MIRROR"] = str(tmp_path / "another")
    res = CliRunner().invoke(cli, ["results", "-m", str(tmp_path / "remote.yaml")])
    assert res.exit_code == 0, res.output
    assert f"train {key}" in res.output and "masks, epoch 1: segment" in res.output
    assert "not in the cache" not in res.output


def test_without_flock_the_marker_protocol_alone_runs_the_cache(tmp_path: Path, monkeypatch) -> None:
    """A filesystem without flock (ENOLCK, as some network mounts): parts are still built once each
    and the result equals a run with locks."""
    import errno

    import jdof_pipe.cache.lock as lock

    with_locks = _toy(tmp_path, str(tmp_path / "a"), "a.yaml")
    run(with_locks, TOY, workers=1, echo=quiet)

    def no_flock(fd: int, op: int) -> None:
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(lock.fcntl, "flock", no_flock)
    without = _toy(tmp_path, str(tmp_path / "b"), "b.yaml")
    reps = run(without, TOY, workers=1, echo=quiet)
    assert [len(r.built) for r in reps] == [4, 1] and all(r.complete for r in reps)
    a, b = resolve(with_locks, TOY)["total"].entry, resolve(without, TOY)["total"].entry
    assert a.file("total.json").read_bytes() == b.file("total.json").read_bytes()


def test_predict_reads_a_folder_on_the_store(s3_env, tmp_path: Path) -> None:
    """``predict s3://bucket/seq`` writes the same files as ``predict <local copy of seq>``."""
    import cv2
    import numpy as np
    from click.testing import CliRunner

    from jdof_pipe.cli.main import cli
    from tests.eval_world import save_train_checkpoint, tiny_nets

    ckpt = tmp_path / "checkpoint.pt"
    save_train_checkpoint(ckpt, tiny_nets(7), input_size=[64, 32])
    seq = tmp_path / "seq"
    seq.mkdir()
    rng = np.random.default_rng(0)
    for i in range(3):
        cv2.imwrite(str(seq / f"f{i}.png"), rng.integers(0, 255, (40, 72, 3), dtype=np.uint8))
    bucket = s3_env.bucket()
    fs, base = filesystem(bucket)
    fs.put(str(seq), f"{base}/seq", recursive=True)
    outs = {}
    for name, src in (("local", str(seq)), ("store", f"{bucket}/seq")):
        res = CliRunner().invoke(cli, ["predict", "--checkpoint", str(ckpt), src, "--out", str(tmp_path / name)])
        assert res.exit_code == 0, res.output
        outs[name] = {p.relative_to(tmp_path / name).as_posix(): p.read_bytes()
                      for p in sorted((tmp_path / name).rglob("*")) if p.is_file()}
    assert outs["local"] == outs["store"] and len(outs["local"]) >= 6
    res = CliRunner().invoke(cli, ["predict", "--checkpoint", str(ckpt), f"{bucket}/nothing", "--out",
                                   str(tmp_path / "x")])
    assert res.exit_code == 2 and "no such object or prefix" in res.output


def test_train_preempted_on_one_machine_resumes_on_another(s3_env, tmp_path: Path, stage_nets: dict) -> None:
    """SIGUSR2 mid-epoch with a remote cache: the resume checkpoint is on the store, a fresh mirror (a
    requeue on another node) resumes from it, and the weights equal an uninterrupted local run's."""
    train = {"epochs": 2, "batch_size": 1, "max_steps_per_epoch": 6, "refresh_every": 1, "checkpoint_every": 0,
             "num_workers": 0, "device": "cpu", "models": stage_nets}
    m = tmp_path / "m.yaml"
    m.write_text(yaml.safe_dump({"seed": 5, "deterministic": True, "datasets": {"synthetic": {"format": "synth"}},
                                 "stages": {**UPSTREAM, "train": {"params": train}}}))
    local = load_manifest(m, TRAIN_REG, cache_root=str(tmp_path / "cache"))
    run(local, TRAIN_REG, workers=1, echo=quiet)
    url = s3_env.bucket() + "/cache"
    run(load_manifest(m, TRAIN_REG, cache_root=url), TRAIN_REG, ["segment"], workers=1, echo=quiet)
    env = {**cli_env(), **s3_env.env(), "JDOF_MIRROR": str(tmp_path / "node1")}
    entry = resolve(load_manifest(m, TRAIN_REG, cache_root=url), TRAIN_REG)["train"].entry
    log = Path(str(entry.path).replace(os.environ["JDOF_MIRROR"], env["JDOF_MIRROR"])) / "work/metrics.csv"
    proc = _cli("run", "train", "-m", str(m), "--cache-root", url, env=env)
    deadline = time.monotonic() + 120
    while not (log.is_file() and log.read_text().count("\n") >= 3) and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGUSR2)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 75, err[-2000:]
    fs, base = filesystem(url)
    assert fs.exists(f"{base}/train/{entry.key}/work/last.pt")
    env["JDOF_MIRROR"] = str(tmp_path / "node2")
    proc = _cli("run", "train", "-m", str(m), "--cache-root", url, env=env)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-2000:]
    import torch

    from jdof_pipe.checkpoint import load_checkpoint

    ref = load_checkpoint(resolve(local, TRAIN_REG)["train"].entry.file("checkpoint.pt"), kind="train")
    (tmp_path / "resumed.pt").write_bytes(fs.cat_file(f"{base}/train/{entry.key}/checkpoint.pt"))
    got = load_checkpoint(tmp_path / "resumed.pt", kind="train")
    for net in ("depth", "pose", "flow"):
        assert all(torch.equal(v, got["models"][net][k]) for k, v in ref["models"][net].items()), net
    assert ref["state"]["step"] == got["state"]["step"] == 8  # 2 epochs of 4 samples
    assert ref["state"]["mask_history"] == got["state"]["mask_history"]
    assert not fs.exists(f"{base}/train/{entry.key}/work/last.pt")  # dropped once complete


def test_cache_ls_and_verify_read_the_store(s3_env, tmp_path: Path, monkeypatch) -> None:
    """``cache ls`` / ``cache verify`` on ``--cache-root s3://...`` from a machine with an empty mirror
    see the store's entries, and verify names a damaged object on the store."""
    from click.testing import CliRunner

    from jdof_pipe.cli.main import cli

    url = s3_env.bucket() + "/cache"
    run(_toy(tmp_path, url), TOY, workers=1, echo=quiet)
    monkeypatch.setenv("JDOF_MIRROR", str(tmp_path / "elsewhere"))
    res = CliRunner().invoke(cli, ["cache", "ls", "--cache-root", url, "--json"])
    assert res.exit_code == 0, res.output
    listed = json.loads(res.output)
    assert sorted(e["stage"] for e in listed) == ["count", "total"] and all(e["status"] == "complete" for e in listed)
    assert all(e["bytes"] > 0 and e["parts_done"] == e["parts"] for e in listed)  # from the markers
    res = CliRunner().invoke(cli, ["cache", "verify", "--cache-root", url])
    assert res.exit_code == 0, res.output
    fs, base = filesystem(url)
    key = resolve(_toy(tmp_path, url), TOY)["count"].key
    fs.pipe_file(f"{base}/count/{key}/numbers/001.json", b"damaged")
    res = CliRunner().invoke(cli, ["cache", "verify", "--cache-root", url])
    assert res.exit_code == 1 and "numbers/001.json" in res.output and "checksum mismatch" in res.output
