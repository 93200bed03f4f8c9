"""Shared CLI plumbing: the error-to-exit-code mapping and the manifest/cache options."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path
from typing import Any

import click

from jdof_pipe.errors import Interrupted, StageFailed, UserError
from jdof_pipe.manifest import Manifest, load_manifest
from jdof_pipe.registry import Registry

# OpenCV logs its own warnings about broken images to stderr ("[ WARN:0@0.03] global grfmt_png.cpp
# ..."); the readers already turn every undecodable image into a UserError naming it, so the CLI keeps
# stderr to that one line. (Set before cv2 is first imported; pool workers inherit it.)
os.environ.setdefault("OPENCV_LOG_LEVEL", "SILENT")


RESUME_HINT = "rerun the same command to resume (finished parts are kept; nothing half-written is visible)"


def _raise_interrupted(signum: int, frame: Any) -> None:
    raise Interrupted(signum)


class Group(click.Group):
    """A click group that turns :class:`UserError` into one line + exit 2, a failed stage into exit 1,
    and SIGINT / SIGTERM into one line + exit 130 / 143 (128 + the signal's number)."""

    def invoke(self, ctx: click.Context) -> Any:
        if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
            signal.signal(signal.SIGTERM, _raise_interrupted)
        stopped_by = None
        try:
            return self._invoke(ctx)
        except KeyboardInterrupt:
            stopped_by = signal.SIGINT
        except Interrupted as exc:
            stopped_by = signal.Signals(exc.signum)
        click.echo(f"interrupted ({stopped_by.name}): {RESUME_HINT}", err=True)
        sys.exit(128 + stopped_by)

    def _invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except UserError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(2)
        except StageFailed as exc:
            import traceback

            cause = exc.__cause__
            if cause is not None:
                traceback.print_exception(type(cause), cause, cause.__traceback__, file=sys.stderr)
            click.echo(f"error: {exc}", err=True)
            sys.exit(1)


manifest_option = click.option(
    "-m", "--manifest", "manifest_path", required=True, type=click.Path(dir_okay=False, path_type=Path),
    help="The manifest (YAML) that drives the pipeline.")
cache_root_option = click.option(
    "--cache-root", type=str, default=None,
    help="Cache folder or object-storage URL (s3://bucket/prefix, worked on in a local mirror under "
         "$JDOF_MIRROR); overrides $JDOF_CACHE and the manifest's cache_root.")


def open_manifest(path: Path, cache_root: str | Path | None) -> tuple[Manifest, Registry]:
    """The manifest, checked in full (its ``ablation:`` section too), and the installed stages."""
    from jdof_pipe.ablation.spec import parse_ablation

    registry = Registry.from_entry_points()
    return load_manifest(path, registry, cache_root, sections={"ablation": parse_ablation}), registry


def default_cache_root(cache_root: str | Path | None) -> Path:
    """The cache folder for commands without a manifest; for a URL its mirror, with every entry's
    metadata pulled from the store."""
    import os

    from jdof_pipe.manifest.load import DEFAULT_CACHE_ROOT
    from jdof_pipe.storage import is_url, local_path, open_mirror

    value = str(cache_root or os.environ.get("JDOF_CACHE") or DEFAULT_CACHE_ROOT)
    if not is_url(value):
        return Path(local_path(value)).expanduser().resolve()
    from jdof_pipe.cache.entry import Entry
    from jdof_pipe.cache.mirror import pull_state
    from jdof_pipe.cache.remote import remote_of

    root = open_mirror(value)
    remote = remote_of(root)
    assert remote is not None
    for stage, key in remote.entries():
        pull_state(Entry(root, stage, key))
    return root
