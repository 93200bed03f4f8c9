"""``submit`` / ``status`` on SLURM.

(a) Always: script rendering and missing-part arrays against a fake ``sbatch`` on PATH; the
    recorded array tasks, run through the real runner as ``--shard-index TASK --num-shards N``, build
    exactly the missing parts.
(b) With ``JDOF_SLURM_TEST=1`` (root + apt): a real single-node cluster (``scripts/slurm-local.sh``,
    started here unless one answers ``scontrol ping``) runs shard -> flow -> segment of a small copy of
    the demo manifest as chained arrays; the cache must equal a local run's, file for file.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from jdof_pipe.cli.common import Group
from jdof_pipe.cli.submit_cmd import status, submit as submit_cmd
from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.scheduler.jobs import load_jobs
from jdof_pipe.scheduler.sbatch import array_option
from jdof_pipe.scheduler.status import JobState, parse_scontrol, parse_squeue
from jdof_pipe.scheduler.submit import submit
from jdof_pipe.scheduler.tasks import TaskPlan, compress_ids
from tests.slurm_fakes import STAGES, fake_slurm, sbatch_calls

REG = Registry(STAGES)
ROOT = Path(__file__).resolve().parents[1]


def _quiet(_: str) -> None:
    pass


@pytest.fixture()
def fakes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    d = tmp_path / "fake"
    monkeypatch.setenv("PATH", f"{fake_slurm(d)}{os.pathsep}{os.environ['PATH']}")
    return d


def _manifest(tmp_path: Path, n: int = 5, count_res: dict | None = None):
    body = {"cache_root": "cache", "stages": {"count": {"params": {"n": n}, "resources": count_res or {}},
                                              "per": {}, "total": {}, "dist": {}}}
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(body))
    return load_manifest(tmp_path / "m.yaml", REG)


def _sbatch_headers(text: str) -> dict[str, str]:
    return dict(m.groups() for m in re.finditer(r"^#SBATCH --([\w-]+)=?(\S*)$", text, re.M))


def test_compress_ids_and_array_option() -> None:
    assert compress_ids([8, 0, 1, 2, 5, 7]) == "0-2,5,7-8"
    assert compress_ids([3]) == "3" and compress_ids([4, 5]) == "4-5"
    plan = TaskPlan("array", 9, (1, 3, 4), 9, ("001", "003", "004"))
    assert array_option(plan, 2) == "1,3-4%2" and array_option(plan, None) == "1,3-4"


def test_partial_stage_arrays_only_missing_parts_and_each_task_builds_its_part(tmp_path: Path, fakes: Path) -> None:
    man = _manifest(tmp_path, n=5, count_res={"max_concurrent": 2})
    run(man, REG, ["count"], shard_index=0, num_shards=2, workers=1, echo=_quiet)  # parts 000, 002, 004
    subs = submit(man, REG, ["count"], echo=_quiet)
    (sub,) = subs
    assert sub.action == "submitted" and sub.plan.tasks == (1, 3) and sub.plan.num_shards == 5
    entry = resolve(man, REG)["count"].entry
    assert sub.script == entry.path / "slurm" / "submit-1.sbatch" and sub.script.read_text() == sub.text
    hdr = _sbatch_headers(sub.text)
    assert hdr["array"] == "1,3%2" and hdr["output"] == f"{entry.path}/slurm/logs/%A_%a.out"
    assert (entry.path / "slurm" / "logs").is_dir()
    assert '--shard-index "$SLURM_ARRAY_TASK_ID" --num-shards 5' in sub.text
    assert f"-m {man.path} --cache-root {man.cache_root}" in sub.text and sys.executable in sub.text
    assert sbatch_calls(fakes) == [["101", "--parsable", str(sub.script)]]
    assert [j["job_id"] for j in load_jobs(entry)] == ["101"] and load_jobs(entry)[0]["missing"] == ["001", "003"]
    for task in sub.plan.tasks:  # what SLURM would run: task i -> --shard-index i --num-shards 5
        before = entry.done_parts()
        run(man, REG, ["count"], shard_index=task, num_shards=sub.plan.num_shards, workers=1, echo=_quiet)
        assert entry.done_parts() - before == {f"{task:03d}"}
    assert entry.is_complete()
    assert submit(man, REG, ["count"], echo=_quiet)[0].action == "complete" and len(sbatch_calls(fakes)) == 1


def test_num_shards_caps_the_array(tmp_path: Path, fakes: Path) -> None:
    man = _manifest(tmp_path, n=5, count_res={"num_shards": 2})
    run(man, REG, ["count"], shard_index=0, num_shards=5, workers=1, echo=_quiet)
    run(man, REG, ["count"], shard_index=2, num_shards=5, workers=1, echo=_quiet)
    run(man, REG, ["count"], shard_index=4, num_shards=5, workers=1, echo=_quiet)  # 001, 003 missing
    (sub,) = submit(man, REG, ["count"], echo=_quiet)
    assert sub.plan.tasks == (1,) and sub.plan.num_shards == 2  # 1 % 2 == 3 % 2 == 1: one task owns both
    run(man, REG, ["count"], shard_index=1, num_shards=2, workers=1, echo=_quiet)
    assert resolve(man, REG)["count"].entry.is_complete()


def test_chain_resources_and_unknown_part_lists(tmp_path: Path, fakes: Path) -> None:
    res = {"cpus": 2, "gpus": 1, "mem": "3G", "time": "00:05:00", "partition": "gpu", "account": "proj1",
           "max_concurrent": 3}
    man = _manifest(tmp_path, n=4, count_res=res)
    subs = {s.stage: s for s in submit(man, REG, echo=_quiet)}
    assert list(subs) == ["count", "per", "dist", "total"] and all(s.action == "submitted" for s in subs.values())
    ids = {name: s.job_id for name, s in subs.items()}
    assert ids == {"count": "101", "per": "102", "dist": "103", "total": "104"}
    calls = {c[0]: c[1:] for c in sbatch_calls(fakes)}
    assert calls["101"] == ["--parsable", str(subs["count"].script)]
    assert calls["102"] == ["--parsable", "--dependency=afterok:101", str(subs["per"].script)]
    assert calls["103"] == ["--parsable", "--dependency=afterok:102", str(subs["dist"].script)]
    assert calls["104"] == ["--parsable", "--dependency=afterok:101", str(subs["total"].script)]
    hdr = _sbatch_headers(subs["count"].text)
    assert {k: hdr[k] for k in ("array", "cpus-per-task", "gpus", "mem", "time", "partition", "account")} == {
        "array": "0-3%3", "cpus-per-task": "2", "gpus": "1", "mem": "3G", "time": "00:05:00", "partition": "gpu",
        "account": "proj1"}
    assert hdr["chdir"] == str(Path.cwd()) and "kill-on-invalid-dep" in hdr
    # per's parts are unknown until count is built: one task per count part, the runner's modulo rule
    assert subs["per"].plan.n_parts is None and subs["per"].plan.tasks == (0, 1, 2, 3)
    assert '--num-shards 4' in subs["per"].text
    assert "array" not in _sbatch_headers(subs["total"].text) and "--shard-index" not in subs["total"].text
    for name in ("count", "per", "total", "dist"):
        script = subs[name].script
        assert subprocess.run(["bash", "-n", str(script)]).returncode == 0, name  # valid shell


def test_distributed_script_runs_srun_torchrun_with_usr2_requeue(tmp_path: Path, fakes: Path) -> None:
    man = _manifest(tmp_path, n=2)
    subs = {s.stage: s for s in submit(man, REG, ["dist"], dry_run=True, echo=_quiet)}
    text = subs["dist"].text
    hdr = _sbatch_headers(text)
    assert hdr["nodes"] == "1" and hdr["ntasks-per-node"] == "1" and hdr["gpus-per-node"] == "4"
    assert hdr["cpus-per-task"] == "8" and hdr["signal"] == "B:USR2@300" and "requeue" in hdr
    assert hdr["open-mode"] == "append" and hdr["time"] == "02:00:00"
    assert re.search(r'torch\.distributed\.run --nnodes "\$SLURM_NNODES" --nproc_per_node 4 \\\n'
                     r'  --rdzv_backend c10d --rdzv_endpoint "\$head:29500"', text)
    assert 'scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1' in text
    assert 'scontrol requeue "$SLURM_JOB_ID"' in text and "run dist -m" in text
    from jdof_pipe.scheduler.submit import SubmitOptions

    three = submit(man, REG, ["dist"], dry_run=True, opts=SubmitOptions(nodes=3, signal_seconds=90), echo=_quiet)
    hdr3 = _sbatch_headers(three[-1].text)
    assert hdr3["nodes"] == "3" and hdr3["signal"] == "B:USR2@90"


def test_dry_run_writes_and_submits_nothing(tmp_path: Path, fakes: Path) -> None:
    man = _manifest(tmp_path, n=3)
    printed: list[str] = []
    subs = submit(man, REG, dry_run=True, echo=printed.append)
    assert [s.action for s in subs] == ["dry-run"] * 4 and not man.cache_root.exists()
    assert sbatch_calls(fakes) == []
    text = "\n".join(printed)
    assert text.count("#!/bin/bash") == 4 and "--dependency=afterok:<job of count>" in text


def test_active_job_is_reused_not_resubmitted(tmp_path: Path, fakes: Path) -> None:
    man = _manifest(tmp_path, n=3)
    first = {s.stage: s.job_id for s in submit(man, REG, ["per"], echo=_quiet)}
    assert first == {"count": "101", "per": "102"}
    (fakes / "squeue.txt").write_text("101_0|RUNNING\n101_1|PENDING\n101_2|PENDING\n102_0|PENDING\n")
    again = {s.stage: (s.action, s.job_id) for s in submit(man, REG, ["per", "total"], echo=_quiet)}
    assert again == {"count": ("queued", "101"), "per": ("queued", "102"), "total": ("submitted", "103")}
    assert sbatch_calls(fakes)[-1][1:3] == ["--parsable", "--dependency=afterok:101"]
    (fakes / "squeue.txt").write_text("101_0|COMPLETED\n101_1|FAILED\n101_2|COMPLETED\n")
    assert submit(man, REG, ["count"], echo=_quiet)[0].action == "submitted"  # failed: submit again


def test_status_parsers() -> None:
    assert parse_squeue("7_0|RUNNING\n7_1|PENDING\n8|RUNNING\n70_1|FAILED\n", "7") == {"0": "RUNNING", "1": "PENDING"}
    rec = ("JobId=9 ArrayJobId=9 ArrayTaskId=3-5%2 JobState=PENDING Reason=JobArrayTaskLimit\n"
           "JobId=12 ArrayJobId=9 ArrayTaskId=1 JobState=FAILED Reason=NonZeroExitCode\n")
    assert parse_scontrol(rec) == {"3": "PENDING", "4": "PENDING", "5": "PENDING", "1": "FAILED"}
    assert parse_scontrol("JobId=4 JobName=x JobState=COMPLETED Reason=None\n") == {"": "COMPLETED"}
    st = JobState("9", {"3": "PENDING", "4": "PENDING", "1": "FAILED"})
    assert st.summary() == "2 PENDING, 1 FAILED" and st.active
    assert JobState("9", {"1": "FAILED"}).active is False and JobState("9").summary() == "GONE"


def _group() -> Group:
    g = Group()
    g.add_command(submit_cmd)
    g.add_command(status)
    return g


def _synth_manifest(tmp_path: Path) -> Path:
    p = tmp_path / "s.yaml"
    p.write_text("cache_root: c\ndatasets:\n  synthetic: {format: synth}\nstages:\n  synth:\n"
                 "    params: {drives: 3, flow2015_pairs: 0, cityscapes_sequences: 0, test_drives: 1}\n"
                 "    resources: {partition: nope}\n")
    return p


def test_cli_submit_status_and_errors(tmp_path: Path, fakes: Path) -> None:
    m = _synth_manifest(tmp_path)
    res = CliRunner().invoke(_group(), ["submit", "-m", str(m), "--dry-run"])
    assert res.exit_code == 0 and "#SBATCH --array=0-2" in res.output and "#SBATCH --partition=nope" in res.output
    (fakes / "sbatch.fail").touch()
    res = CliRunner().invoke(_group(), ["submit", "-m", str(m)])
    assert res.exit_code == 2 and "stage synth:" in res.output and "invalid partition" in res.output
    (fakes / "sbatch.fail").unlink()
    res = CliRunner().invoke(_group(), ["submit", "-m", str(m), "--json"])
    assert res.exit_code == 0 and json.loads(res.output)[0]["job_id"] == "101"
    (fakes / "squeue.txt").write_text("101_0|RUNNING\n101_1|RUNNING\n101_2|PENDING\n")
    res = CliRunner().invoke(_group(), ["status", "-m", str(m)])
    assert res.exit_code == 0 and re.search(r"synth\s+\w+\s+missing\s+job 101: 2 RUNNING, 1 PENDING", res.output)
    res = CliRunner().invoke(_group(), ["submit", "-m", str(m), "nosuchstage"])
    assert res.exit_code == 2 and "unknown stage 'nosuchstage'" in res.output


# ---------------------------------------------------------------------------------------------
# (b) a real single-node cluster
# ---------------------------------------------------------------------------------------------

SLURM_SCRIPT = ROOT / "scripts" / "slurm-local.sh"
TINY = {"seed": 3, "deterministic": True, "workers": 1, "datasets": {"synthetic": {"format": "synth"}},
        "stages": {"synth": {"params": {"width": 128, "height": 48, "drives": 3, "frames_per_drive": 8,
                                        "test_drives": 1, "flow2015_pairs": 0, "cityscapes_sequences": 0}},
                   "shard": {"params": {"dataset": "synthetic", "split": "demo/train_files.txt", "width": 128,
                                        "height": 48, "samples_per_shard": 3},
                             "resources": {"cpus": 1, "mem": "1G", "time": "00:10:00", "max_concurrent": 2}},
                   "flow": {"params": {"source": "dis", "dis_preset": "medium"},
                            "resources": {"cpus": 1, "mem": "1G", "time": "00:10:00"}},
                   "segment": {"params": {"mode": "paper", "min_area": 100},
                               "resources": {"cpus": 1, "mem": "1G", "time": "00:10:00"}}}}


def _cluster_up() -> bool:
    if shutil.which("scontrol") is None or not Path(os.environ["SLURM_CONF"]).is_file():
        return False
    res = subprocess.run(["scontrol", "ping"], capture_output=True, text=True)
    return res.returncode == 0 and "UP" in res.stdout


@pytest.fixture(scope="module")
def cluster():
    """A running cluster: the one ``.ci/run`` started, else ours (stopped by PID afterwards). It runs
    on the script's private config (``SLURM_CONF``, own ports), never the machine's /etc/slurm."""
    if os.environ.get("JDOF_SLURM_TEST") != "1":
        pytest.skip("real SLURM test: set JDOF_SLURM_TEST=1 (needs root + apt; scripts/slurm-local.sh run-test)")
    conf = subprocess.run(["bash", str(SLURM_SCRIPT), "conf"], capture_output=True, text=True, check=True)
    assert not conf.stdout.strip().startswith("/etc/")
    system = Path("/etc/slurm/slurm.conf")
    system_before = system.read_bytes() if system.is_file() else None  # a machine's own SLURM: left alone
    saved = os.environ.get("SLURM_CONF")
    os.environ["SLURM_CONF"] = conf.stdout.strip()  # the library's sbatch/squeue/scontrol calls inherit it
    started = not _cluster_up()
    t0 = time.perf_counter()
    if started:
        res = subprocess.run(["bash", str(SLURM_SCRIPT), "start"], capture_output=True, text=True, timeout=900)
        assert res.returncode == 0, res.stdout + res.stderr
    print(f"\ncluster {'install+start' if started else 'already up'}: {time.perf_counter() - t0:.1f} s")
    yield
    if started:
        subprocess.run(["bash", str(SLURM_SCRIPT), "stop"], capture_output=True, text=True, timeout=120)
    assert (system.read_bytes() if system.is_file() else None) == system_before
    if saved is None:
        os.environ.pop("SLURM_CONF", None)
    else:
        os.environ["SLURM_CONF"] = saved


def _jdof() -> list[str]:
    """The real CLI; until ``submit``/``status`` are wired into it, the same group plus them."""
    from jdof_pipe.cli.main import cli

    if "submit" in cli.commands:
        return [sys.executable, "-m", "jdof_pipe.cli.main"]
    return [sys.executable, "-c", "import sys; from jdof_pipe.cli.main import cli; from jdof_pipe.cli.submit_cmd "
            "import submit, status; cli.add_command(submit); cli.add_command(status); cli(prog_name='jdof-pipe')"]


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    res = subprocess.run([*_jdof(), *args], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert res.returncode == 0, f"{args}: {res.stdout}\n{res.stderr}"
    return res


def _wait(job_ids: list[str], timeout: float = 600) -> None:
    from jdof_pipe.scheduler.status import job_state

    deadline = time.time() + timeout
    while time.time() < deadline:
        if not any(job_state(j).active for j in job_ids):
            return
        time.sleep(0.5)
    raise AssertionError(f"jobs {job_ids} still active after {timeout} s")


def _files(cache: Path) -> dict[tuple[str, str], dict[str, str]]:
    from jdof_pipe.cache.store import iter_entries

    return {(e.stage, e.key): e.files() for e in iter_entries(cache) if e.is_complete()}


def test_real_cluster_arrays_equal_local_run(tmp_path: Path, cluster: None) -> None:
    m = tmp_path / "tiny.yaml"
    m.write_text(yaml.safe_dump(TINY))
    # two cache roots: no entry records where its cache lives, so the two runs must agree byte for byte
    t0 = time.perf_counter()
    _cli("run", "all", "-m", str(m), "--cache-root", str(tmp_path / "local"), "--workers", "1")
    local = _files(tmp_path / "local")
    assert {s for s, _ in local} == {"synth", "shard", "flow", "segment"}
    t_local = time.perf_counter() - t0
    cache = tmp_path / "cluster"

    t0 = time.perf_counter()
    _cli("run", "synth", "-m", str(m), "--cache-root", str(cache), "--workers", "1")
    _cli("run", "shard", "-m", str(m), "--cache-root", str(cache), "--shard-index", "0", "--num-shards", "2")
    subs = {s["stage"]: s for s in json.loads(_cli("submit", "-m", str(m), "--cache-root", str(cache),
                                                   "--json").stdout)}
    assert subs["synth"]["action"] == "complete"
    assert subs["shard"]["tasks"] == [1, 3] and subs["shard"]["num_shards"] == 4  # 0 and 2 were built here
    assert subs["flow"]["dependency"] == [subs["shard"]["job_id"]] and subs["flow"]["tasks"] == [0, 1, 2, 3]
    assert subs["segment"]["dependency"] == [subs["flow"]["job_id"]]
    _wait([subs[s]["job_id"] for s in ("shard", "flow", "segment")])
    t_cluster = time.perf_counter() - t0
    assert _files(cache) == local  # same keys, same files, same sha256 in every part marker
    out = _cli("status", "-m", str(m), "--cache-root", str(cache)).stdout
    for stage in ("shard", "flow", "segment"):
        n = len(subs[stage]["tasks"])
        assert re.search(rf"^{stage}\s+\w+\s+done\s+job {subs[stage]['job_id']}: {n} COMPLETED$", out, re.M), out
        logs = sorted(p.name for p in (cache / stage).glob("*/slurm/logs/*.out"))
        assert logs == [f"{subs[stage]['job_id']}_{t}.out" for t in subs[stage]["tasks"]]
    print(f"local run {t_local:.1f} s; cluster: local synth + half of shard, then 3 chained arrays {t_cluster:.1f} s")


def _restarts(job: str) -> int:
    res = subprocess.run(["scontrol", "show", "job", "-o", job], capture_output=True, text=True)
    found = re.search(r"\bRestarts=(\d+)", res.stdout)
    return int(found.group(1)) if found else 0


@pytest.mark.skipif(os.environ.get("JDOF_SLURM_REQUEUE_TEST") != "1",
                    reason="real USR2/requeue cycle: set JDOF_SLURM_REQUEUE_TEST=1 (its job stayed PENDING on a "
                           "loaded CI machine; the fake-srun requeue tests in test_slurm_requeue.py always run)")
def test_real_cluster_distributed_usr2_checkpoint_requeue_resume(tmp_path: Path, cluster: None) -> None:
    from jdof_pipe.scheduler.sbatch import render_script
    from jdof_pipe.scheduler.status import job_state
    from tests.slurm_fakes import WORKER, distributed_spec, free_port

    worker, out = tmp_path / "worker.py", tmp_path / "out"
    worker.write_text(WORKER)
    out.mkdir()
    nproc = min(2, os.cpu_count() or 1)
    spec = distributed_spec(tmp_path, worker, nproc, free_port())
    spec.log_dir.mkdir(parents=True)
    script = tmp_path / "train.sbatch"
    script.write_text(render_script(spec))
    t0 = time.perf_counter()
    job = subprocess.run(["sbatch", "--parsable", str(script)], env=dict(os.environ, JDOF_TEST_OUT=str(out)),
                         capture_output=True, text=True, check=True).stdout.strip()
    try:
        deadline = time.time() + 120
        while not all((out / f"started-{r}").exists() for r in range(nproc)):
            assert time.time() < deadline and job_state(job).active, f"workers did not start: {job_state(job)}"
            time.sleep(0.2)
        # what --signal=B:USR2@S does S seconds before the time limit
        subprocess.run(["scancel", "--batch", "--signal=USR2", job], check=True)
        while _restarts(job) < 1:
            assert time.time() < deadline, f"job {job} was not requeued: {job_state(job)}"
            time.sleep(0.2)
        _wait([job], 300)  # it restarts after the cluster's cred_expire (scripts/slurm-local.sh: 10 s)
    finally:
        if job_state(job).active:
            subprocess.run(["scancel", job])
    assert job_state(job).tasks == {"": "COMPLETED"} and _restarts(job) == 1
    for r in range(nproc):
        assert (out / f"ckpt-{r}").read_text() == str(nproc) and (out / f"resumed-{r}").read_text() == str(nproc)
    log = (spec.log_dir / f"{job}.out").read_text()
    assert "workers exited (0) after USR2; requeueing" in log
    print(f"distributed USR2 -> checkpoint -> requeue -> resume: {time.perf_counter() - t0:.1f} s")
