"""Build the parts of one entry: each under its per-part flock (so concurrent runs never build the
same part twice at once), in this process or a forkserver process pool with a tqdm bar. A part
re-hashes the input files it reads first (:mod:`jdof_pipe.cache.reads`) and is committed
atomically (:meth:`Entry.commit_part`); an interrupt stops the pool's workers at once.
"""

from __future__ import annotations

import collections
import errno
import multiprocessing as mp
import os
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from jdof_pipe.cache.entry import FINAL
from jdof_pipe.cache.reads import check_reads
from jdof_pipe.errors import Interrupted, StageFailed, UserError
from jdof_pipe.progress import progress
from jdof_pipe.registry import Registry
from jdof_pipe.stage import Context

DISK_FULL = (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)  # no space, file-size limit, quota


# parts built by this process, per stage: the first part of a stage a process builds also pays its
# imports and set-up (``warm: false`` in its marker, which ``plan --estimate`` separates out)
_built_here: collections.Counter[str] = collections.Counter()


def cpu_seconds() -> float:
    """CPU time of this process and its waited-for children (user + system), for the part markers
    that ``plan --estimate`` projects from."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def ddp_rank() -> tuple[int, int]:
    """``(rank, world_size)`` from torchrun's environment (``(0, 1)`` outside torchrun)."""
    return int(os.environ.get("RANK", "0")), int(os.environ.get("WORLD_SIZE", "1"))


def _build_part_follower(ctx: Context, part: str) -> str:
    """A non-zero DDP rank of a distributed stage: run the part's code, commit nothing."""
    import tempfile

    from jdof_pipe.stage import PartWriter

    if ctx.entry.marker(part) is not None:
        return "done"
    with tempfile.TemporaryDirectory(prefix=f"jdof-rank{ddp_rank()[0]}-") as tmp:
        ctx.stage.run_part(ctx, part, PartWriter(Path(tmp), part))
    return "built"


def build_part(ctx: Context, part: str, wait: bool = False) -> str:
    """Build one part under its lock: returns ``built``, ``done`` (already there) or ``busy``."""
    if ctx.stage.distributed and part != FINAL and ddp_rank()[0] != 0:
        return _build_part_follower(ctx, part)
    entry = ctx.entry
    lock = entry.lock(part)
    lock.blocking = wait
    with lock:
        if not lock.acquired:
            return "busy"
        if entry.marker(part) is not None:
            return "done"
        read = check_reads(ctx.stage.name, part, ctx.inputs)  # nothing is built on damaged bytes
        writer = entry.start_part(part)
        t0, c0 = time.perf_counter(), cpu_seconds()
        try:
            if part == FINAL:
                assert ctx.stage.finalize is not None
                ctx.stage.finalize(ctx, writer)
            else:
                ctx.stage.run_part(ctx, part, writer)
            warm = _built_here[ctx.stage.name] > 0
            _built_here[ctx.stage.name] += 1
            entry.commit_part(writer, time.perf_counter() - t0, read, cpu_seconds() - c0, warm=warm)
        except BaseException as exc:
            shutil.rmtree(writer.staging, ignore_errors=True)
            if isinstance(exc, OSError) and exc.errno in DISK_FULL:
                what = exc.filename or f"its files in {entry.path}"
                raise UserError(f"stage {ctx.stage.name} part {part}: {os.strerror(exc.errno)} while writing {what}; "
                                "the part was discarded (free space or raise the limit, then rerun)") from None
            raise
    return "built"


def _pool_job(stage_name: str, ctx_fields: tuple, part: str) -> tuple[str, str]:
    """Process-pool entry point: re-load the stage from the registry (stages are not pickled)."""
    from jdof_pipe.determinism import configure

    registry = Registry.from_entry_points()
    ctx = Context(registry.get(stage_name), *ctx_fields, registry=registry)
    configure(ctx.deterministic, ctx.seed)
    return part, build_part(ctx, part)


def _ctx_fields(ctx: Context) -> tuple:
    return (ctx.params, ctx.manifest, ctx.inputs, ctx.entry, ctx.seed, ctx.deterministic)


_TRACKER_QUIET = "ignore:resource_tracker:UserWarning"


def _ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the main process, which stops them (:func:`_stop_pool_workers`):
    a worker that raised KeyboardInterrupt itself would print its traceback below the one line."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_pool_workers(pool: ProcessPoolExecutor) -> None:
    """On an interrupt, end the pool's workers now instead of waiting for their parts (a killed part
    leaves only its temp folder, which the next run discards)."""
    for child in mp.active_children():
        child.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


def _build_here(ctx: Context, part: str, wait: bool = False) -> str:
    """:func:`build_part` in this process, which keeps its torch thread count: a stage's part may set
    it for a pool worker (the flow stage's nets run on one thread), and here it would outlive the part
    (a trainer refreshing its masks would go on with one thread, slower and with other numerics)."""
    torch = sys.modules.get("torch")
    threads = torch.get_num_threads() if torch is not None else None
    try:
        return build_part(ctx, part, wait=wait)
    finally:
        if threads is not None:
            torch.set_num_threads(threads)


def build_parts(ctx: Context, parts: list[str], workers: int, pooled: bool) -> dict[str, str]:
    results: dict[str, str] = {}
    bar = progress(len(parts), ctx.stage.name, "part")
    try:
        if workers <= 1 or len(parts) <= 1 or not pooled:
            for part in parts:
                results[part] = _build_here(ctx, part)
                bar.update(1)
        else:
            mp_ctx = mp.get_context("forkserver")
            # An interrupt ends the workers before the pool's queues are closed; multiprocessing's
            # resource tracker (started with this interpreter's -W options) then unlinks their
            # semaphores itself and would say so on stderr, below the one "interrupted" line.
            if _TRACKER_QUIET not in sys.warnoptions:
                sys.warnoptions.append(_TRACKER_QUIET)
            with ProcessPoolExecutor(max_workers=min(workers, len(parts)), mp_context=mp_ctx,
                                     initializer=_ignore_sigint) as pool:
                futures = [pool.submit(_pool_job, ctx.stage.name, _ctx_fields(ctx), p) for p in parts]
                try:
                    for fut in as_completed(futures):
                        try:
                            part, status = fut.result()
                        except UserError:
                            for f in futures:
                                f.cancel()
                            raise
                        except Exception as exc:  # a bug in a stage: surface it with its stage and part
                            for f in futures:
                                f.cancel()
                            raise StageFailed(f"stage {ctx.stage.name} failed: {type(exc).__name__}: {exc}") from exc
                        results[part] = status
                        bar.update(1)
                except (KeyboardInterrupt, Interrupted):
                    _stop_pool_workers(pool)
                    raise
    finally:
        bar.close()
    # parts another process was building: wait for its lock, then build them if it died
    for part, status in list(results.items()):
        if status == "busy":
            results[part] = _build_here(ctx, part, wait=True)
    return results
