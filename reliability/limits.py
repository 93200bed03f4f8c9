"""Case 3, the environment's limits: an unwritable cache root and a disk that fills up mid-part.

The suite runs as root in CI, where ``chmod 0o500`` stops nothing, so unwritability is made real:

* ``root-under-file``: the cache root is a path below a regular file (every mkdir is ENOTDIR);
* ``root-readonly``: the cache root is a read-only bind mount of itself (EROFS, binding for root
  too), made in a private mount namespace (``unshare -m``) that dies with the command; skipped where
  the environment cannot mount.

A full disk, two ways (both run ``run shard`` on a cache holding only the synth entry):

* ``disk-full-fsize``: ``RLIMIT_FSIZE`` set in the child (``preexec_fn``) with SIGXFSZ ignored, so
  a write past the limit fails with EFBIG; the limit is half the smallest tar shard of the reference;
* ``disk-full-enospc``: a real ENOSPC: a tmpfs sized to hold the synth entry plus half the reference
  shard entry is mounted over the cache path in a private mount namespace; the cache is copied out
  after the run for inspection (skipped where the environment cannot mount).

Expected (the runner's choice, see ``jdof_pipe.runner``): exit 2 with one line naming the stage and
part (a UserError: the user frees space), no partial part visible (every marker's files hash right,
nothing left in ``.staging``), and a rerun without the limit completes with outputs equal to the
reference, keeping the parts that completed before the disk filled.
"""

from __future__ import annotations

import resource
import shlex
import shutil
import signal
import subprocess
import time
from pathlib import Path

from reliability.compare import comparable, differences
from reliability.record import Result
from reliability.watch import entry_problems
from reliability.world import ROOT, World, cli, cli_argv, cli_env, one_line_error


def can_mount() -> bool:
    """Whether ``unshare -m`` and a tmpfs mount work here (root with CAP_SYS_ADMIN)."""
    if shutil.which("unshare") is None:
        return False
    probe = subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c",
                            "mount -t tmpfs -o size=64k tmpfs /mnt && umount /mnt"], capture_output=True)
    return probe.returncode == 0


def _in_namespace(script: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c", script], capture_output=True,
                          text=True, timeout=timeout, env=cli_env(), cwd=ROOT)


def root_under_file(world: World) -> Result:
    blocker = world.folder / "limits" / "a-regular-file"
    blocker.parent.mkdir(parents=True, exist_ok=True)
    blocker.write_text("not a folder\n")
    root = blocker / "cache"
    res = cli("run", "synth", "-m", str(world.manifest), "--cache-root", str(root))
    ok, text = one_line_error(res)
    ok = ok and f"{root}: cache root is not writable" in res.stderr
    return Result("limits-root-under-file", "input", f"`run synth --cache-root {blocker.name}/cache` (below a "
                  "regular file)", "exit 2, one line naming the cache root", text, ok)


def root_readonly(world: World, mountable: bool) -> Result:
    action = "`run shard` on a cache (synth complete) that is a read-only bind mount (private mount namespace)"
    if not mountable:
        return Result("limits-root-readonly", "input", action, "exit 2, one line naming the cache root",
                      "skipped: unshare/mount not permitted here", None)
    cache = world.fresh_cache(("synth",))
    q = shlex.quote(str(cache))
    run = " ".join(shlex.quote(a) for a in cli_argv("run", "shard", "-m", str(world.manifest), "--cache-root",
                                                    str(cache)))
    res = _in_namespace(f"mount --bind {q} {q} && mount -o remount,bind,ro {q} && exec {run}")
    ok, text = one_line_error(res)
    ok = ok and f"{cache}: cache root is not writable (Read-only file system)" in res.stderr
    return Result("limits-root-readonly", "input", action, "exit 2, one line naming the cache root (EROFS)", text, ok)


def _after_failure(world: World, cache: Path, res: subprocess.CompletedProcess[str], t0: float, case: str,
                   action: str, seed: int | None = None) -> Result:
    """Check a disk-full run's cache at ``world.cache``, rerun without the limit, compare."""
    key = world.keys["shard"]
    entry_dir = cache / "shard" / key
    one, text = one_line_error(res)
    named = "stage shard part " in res.stderr
    problems, done, _ = entry_problems(entry_dir)
    staging = entry_dir / ".staging"
    leftovers = list(staging.iterdir()) if staging.is_dir() else []
    entry = world.entry("shard", cache)
    markers = {p: entry.marker_path(p).read_bytes() for p in entry.done_parts()}
    rerun = cli("run", "shard", "-m", str(world.manifest), "--cache-root", str(cache), "--workers", "1")
    kept = all(entry.marker_path(p).read_bytes() == b for p, b in markers.items())
    diff = differences(comparable(world.entry("shard")), comparable(entry)) if entry.is_complete() else ["(incomplete)"]
    ok = one and named and not problems and not leftovers and rerun.returncode == 0 and kept and not diff
    obs = (f"{text}; after it: {done} part(s) complete, invariant violations: {problems or 'none'}, staging left: "
           f"{len(leftovers)}; rerun without the limit exit {rerun.returncode}, done parts kept: {kept}, outputs "
           f"{'equal the reference' if not diff else 'DIFFER: ' + ', '.join(diff[:3])}")
    return Result(case, "input", action, "exit 2, one line naming the stage and part; no partial part visible; "
                  "a rerun without the limit completes with the reference's outputs", obs, ok, seed,
                  time.perf_counter() - t0)


def disk_full_fsize(world: World) -> Result:
    ref = world.entry("shard")
    limit = min(ref.file(r).stat().st_size for r in ref.files() if r.endswith(".tar")) // 2

    def limited() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    t0 = time.perf_counter()
    cache = world.fresh_cache(("synth",))
    res = cli("run", "shard", "-m", str(world.manifest), "--cache-root", str(cache), "--workers", "1",
              preexec_fn=limited)
    return _after_failure(world, cache, res, t0, "limits-disk-full-fsize",
                          f"`run shard` with RLIMIT_FSIZE = {limit} bytes (SIGXFSZ ignored: writes fail with EFBIG)")


def _pages_k(path: Path) -> int:
    """KiB a folder's files take on tmpfs (whole 4 KiB pages per file)."""
    return sum(-(-p.stat().st_size // 4096) * 4 for p in path.rglob("*") if p.is_file())


def disk_full_enospc(world: World, mountable: bool) -> Result:
    case = "limits-disk-full-enospc"
    if not mountable:
        return Result(case, "input", "`run shard` on a tmpfs that fills up", "exit 2, one line naming the part",
                      "skipped: unshare/mount not permitted here", None)
    t0 = time.perf_counter()
    src = world.folder / "limits" / "enospc-src"
    shutil.rmtree(src, ignore_errors=True)
    shutil.copytree(world.fresh_cache(("synth",)), src)
    room_k = _pages_k(world.entry("shard").path) // 2
    out = world.folder / "limits" / "enospc-out"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    cache, q = world.cache, shlex.quote(str(world.cache))
    run = " ".join(shlex.quote(a) for a in cli_argv("run", "shard", "-m", str(world.manifest), "--cache-root",
                                                    str(cache), "--workers", "1"))
    o = shlex.quote(str(out))
    script = (f"mount -t tmpfs -o size={2 * _pages_k(src) + 4096}k tmpfs {q} && cp -a {shlex.quote(str(src))}/. {q}/ "
              f"&& used=$(df -k --output=used {q} | tail -1) && mount -o remount,size=$((used + {room_k}))k {q} "
              f"&& df -k --output=size {q} | tail -1 >{o}/size || exit 99; "
              f"{run} >{o}/stdout 2>{o}/stderr; echo $? >{o}/rc; df -k --output=avail {q} | tail -1 >{o}/df; "
              f"mkdir {o}/cache && cp -a {q}/. {o}/cache/")
    ns = _in_namespace(script)
    if ns.returncode != 0 or not (out / "rc").is_file():
        return Result(case, "input", "`run shard` on a tmpfs that fills up", "exit 2, one line naming the part",
                      f"namespace script failed: exit {ns.returncode} {ns.stderr.strip()[-300:]}", False)
    res = subprocess.CompletedProcess([], int((out / "rc").read_text()), (out / "stdout").read_text(),
                                      (out / "stderr").read_text())
    shutil.rmtree(cache, ignore_errors=True)
    (out / "cache").rename(cache)  # back at the path it was built at (the shard index records paths)
    size, free = (out / "size").read_text().strip(), (out / "df").read_text().strip()
    action = (f"`run shard` on a {size} KiB tmpfs mounted over the cache path (the synth entry + {room_k} KiB, "
              f"half the shard entry; {free} KiB free at the end)")
    return _after_failure(world, cache, res, t0, case, action)


def limit_cases(world: World) -> list[Result]:
    mountable = can_mount()
    return [root_under_file(world), root_readonly(world, mountable), disk_full_fsize(world),
            disk_full_enospc(world, mountable)]
