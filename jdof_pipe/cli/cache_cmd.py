"""``jdof-pipe cache ...``: list, show, verify and garbage-collect cache entries."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from jdof_pipe.cache.entry import Entry
from jdof_pipe.cache.reads import stale_reads
from jdof_pipe.cache.store import iter_entries, quarantine_entry, remove_entry, unreferenced
from jdof_pipe.cli.common import cache_root_option, default_cache_root, open_manifest
from jdof_pipe.errors import UserError


@click.group()
def cache() -> None:
    """Inspect and maintain the cache (<cache>/<stage>/<key>/)."""


def _summary(e: Entry) -> dict:
    meta = {"status": "unreadable"} if e.meta_problem() else (e.meta() or {})
    parts = meta.get("parts", [])
    return {"stage": e.stage, "key": e.key, "status": meta.get("status"), "parts_done": len(e.done_parts()),
            "parts": len(parts), "created": meta.get("created"), "host": meta.get("host"),
            "bytes": e.size_bytes(), "path": str(e.path)}


def _human(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024  # type: ignore[assignment]
    return str(n)


@cache.command("ls")
@cache_root_option
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def ls(cache_root: str | None, as_json: bool) -> None:
    """List every entry: stage, key, status, parts, size, creation time."""
    root = default_cache_root(cache_root)
    rows = [_summary(e) for e in iter_entries(root)]
    if as_json:
        click.echo(json.dumps(rows, indent=2))
        return
    if not rows:
        click.echo(f"(no entries under {root})")
    for r in rows:
        click.echo(f"{r['stage']:<16} {r['key']}  {r['status']:<10} {r['parts_done']:>4}/{r['parts']:<4} "
                   f"{_human(r['bytes']):>10}  {r['created']}")
    for r in rows:
        if r["status"] == "unreadable":
            click.echo(f"warning: {r['path']}/meta.json is unreadable; `jdof-pipe cache verify --repair` "
                       "moves the entry aside (and `run` rebuilds it)", err=True)


def _entry(root: Path, ref: str) -> Entry:
    stage, _, key = ref.partition("/")
    if not key or "/" in key or ".." in ref:
        raise UserError(f"expected STAGE/KEY, got {ref!r}")
    e = Entry(root, stage, key)
    if e.meta() is None:
        raise UserError(f"no cache entry {ref} under {root}")
    return e


@cache.command("show")
@click.argument("ref", metavar="STAGE/KEY")
@cache_root_option
def show(ref: str, cache_root: str | None) -> None:
    """Print an entry's meta.json and its parts."""
    e = _entry(default_cache_root(cache_root), ref)
    click.echo(json.dumps(e.meta(), indent=2, sort_keys=True))
    for part in sorted(e.done_parts()):
        m = e.marker(part) or {}
        click.echo(f"part {part}: {len(m.get('files', {}))} files, {_human(m.get('bytes', 0))}, {m.get('seconds')} s")


@cache.command("verify")
@click.option("-m", "--manifest", "manifest_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Only the entries this manifest resolves to.")
@cache_root_option
@click.option("--repair", is_flag=True, help="Forget the damaged parts so that `run` rebuilds only those.")
def verify(manifest_path: Path | None, cache_root: str | None, repair: bool) -> None:
    """Re-hash every committed file; exit 1 naming each missing or changed file, each unreadable
    meta.json, and each part built from input files that have changed since (its marker records
    what it read).

    With --repair the parts holding bad files, and the parts built from changed inputs, are marked
    missing (the entry becomes partial) and the next `jdof-pipe run` rebuilds exactly them; an
    entry with an unreadable meta.json is moved to <cache>/.quarantine/. The exit code is still 1
    when anything was bad.
    """
    if manifest_path is not None:
        from jdof_pipe.resolve import resolve

        manifest, registry = open_manifest(manifest_path, cache_root)
        entries = [n.entry for n in resolve(manifest, registry).values() if n.entry.meta_path.exists()]
    else:
        entries = list(iter_entries(default_cache_root(cache_root)))
    bad = []
    n_files = 0
    unreadable = [e for e in entries if e.meta_problem()]
    stale: dict[str, set[str]] = {}
    for e in entries:
        if e in unreadable:
            bad.append((str(e.meta_path), "corrupt metadata (not the JSON the runner wrote)"))
            continue
        n_files += len(e.files())
        bad += e.verify()
        for part, ref in stale_reads(e):
            stale.setdefault(f"{e.stage}/{e.key}", set()).add(part)
            bad.append((f"{e.path} part {part}", f"built from {ref}, whose files have changed since"))
    for path, problem in bad:
        click.echo(f"BAD {path}: {problem}")
    if repair and bad:
        for e in unreadable:
            click.echo(f"repaired {e.stage}/{e.key}: moved to {quarantine_entry(e)}; `run` rebuilds it")
        for e in entries:
            if e in unreadable:
                continue
            dropped = e.repair(stale.get(f"{e.stage}/{e.key}", set()))
            if dropped:
                click.echo(f"repaired {e.stage}/{e.key}: parts {', '.join(dropped)} will be rebuilt by `run`")
    click.echo(f"verified {len(entries)} entries, {n_files} files: {len(bad)} bad")
    if bad:
        sys.exit(1)


@cache.command("gc")
@click.option("-m", "--manifest", "manifest_paths", multiple=True, required=True,
              type=click.Path(dir_okay=False, path_type=Path), help="Keep what these manifests resolve to (repeatable).")
@cache_root_option
@click.option("--dry-run", is_flag=True, help="List what would be removed.")
def gc(manifest_paths: tuple[Path, ...], cache_root: str | None, dry_run: bool) -> None:
    """Remove entries that no stage of the given manifest(s) resolves to.

    A manifest with an ``ablation:`` section also keeps every entry of its study (each variant and
    seed, full and --quick), and a kept train entry keeps the masks its refresh made."""
    from jdof_pipe.ablation.keep import study_entries
    from jdof_pipe.resolve import resolve

    keep: set[tuple[str, str]] = set()
    root = None
    for mp in manifest_paths:
        manifest, registry = open_manifest(mp, cache_root)
        root = manifest.cache_root
        keep |= {(n.name, n.key) for n in resolve(manifest, registry).values()}
        keep |= study_entries(manifest, registry)
    assert root is not None
    doomed = unreferenced(root, keep)
    for e in doomed:
        click.echo(f"{'would remove' if dry_run else 'removed'} {e.stage}/{e.key} ({_human(e.size_bytes())})")
        if not dry_run:
            remove_entry(e)
    click.echo(f"{len(doomed)} entries {'to remove' if dry_run else 'removed'}, {len(keep)} kept")


def _register() -> None:
    from jdof_pipe.cli.inspect_cmd import query, show_sample

    cache.add_command(show_sample)
    cache.add_command(query)


_register()
