"""``python -m reliability [--quick|--full] [--out docs/RELIABILITY.md] [--json FILE] [--seed N]
[--work DIR] [--group G ...]``: run the fault-injection suite and write its Markdown table.

Exit status 0 when no case failed (skipped cases do not fail the run), 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

from reliability.suite import FULL, GROUP_ORDER, QUICK, commit, machine, run_suite
from reliability.table import render, totals

DEFAULT_SEED = 20240917


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(prog="python -m reliability", description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="the CI subset (default)")
    mode.add_argument("--full", action="store_true", help="every case, 10 kills per stage (~15 min)")
    ap.add_argument("--out", type=Path, default=None, help="Markdown file to write (e.g. docs/RELIABILITY.md)")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED, help="base seed of every case's seed")
    ap.add_argument("--work", type=Path, default=None, help="work folder (default: a temporary one, removed)")
    ap.add_argument("--group", action="append", choices=GROUP_ORDER, help="run only these groups (repeatable)")
    args = ap.parse_args(argv)
    plan, mode_name = (FULL, "full") if args.full else (QUICK, "quick")
    work = args.work or Path(tempfile.mkdtemp(prefix="jdof-reliability-"))
    t0 = time.perf_counter()
    try:
        rows, seconds = run_suite(plan, work.resolve(), args.seed, tuple(args.group or GROUP_ORDER),
                                  echo=lambda s: print(s, flush=True))
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    facts = {"mode": mode_name, "machine": machine(), "date": time.strftime("%Y-%m-%d %H:%M:%S %z"),
             "commit": commit(), "base_seed": args.seed, "seconds": time.perf_counter() - t0,
             "command": " ".join(["python -m reliability", *argv]), "group_seconds": seconds}
    text = render(rows, facts)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    if args.json:
        args.json.write_text(json.dumps({"facts": facts, "rows": [r.to_dict() for r in rows]}, indent=1) + "\n")
    t = totals(rows)
    print(f"{len(rows)} cases: {t['pass']} pass, {t['FAIL']} fail, {t['skip']} skipped "
          f"in {facts['seconds']:.0f} s" + (f" -> {args.out}" if args.out else ""))
    return 1 if t["FAIL"] else 0


if __name__ == "__main__":
    sys.exit(main())
