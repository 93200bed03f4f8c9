"""How much of the demo's result is its seed? The demo's train + evaluation for several seed offsets.

Issue 6 asks that a few CPU minutes of training on the demo manifest lower every loss term and give
better depth than the untrained network. This script reruns the demo's ``train`` stage (and the
evaluations after it) with ``seed_offset`` 0, 1, ... (other initial weights and data order; the
world, shards, flow and masks stay the demo's, so only the first run builds them) and prints, per
offset, the loss probe's initial -> final value of every term (same samples, same masks:
``jdof_pipe.train.probe``) and the Eigen-protocol depth metrics the trained net beats the untrained
one on and a constant depth (median-scaled) beside it, next to the machine.

    python benchmarks/demo_seeds.py [-m manifests/synthetic-demo.yaml] [--seeds 4] [--set epochs=6 ...]

``--set KEY=VALUE`` overrides a train param (YAML value) for every run.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _cli import cli, entry_of  # noqa: E402
from _machine import cores, cpu_model  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TERMS = ("ph", "flow_dp", "flow_net", "total")


def one_run(manifest: dict, folder: Path, cache: Path, offset: int, sets: dict) -> dict:
    """Run ``all`` with this seed offset; returns the train summary's probe and the depth summary."""
    body = json.loads(json.dumps(manifest))
    body["stages"]["train"]["params"].update(sets, seed_offset=offset)
    path = folder / f"seed{offset}.yaml"
    path.write_text(yaml.safe_dump(body))
    t0 = time.perf_counter()
    out = cli("run", "all", "-m", str(path), "--cache-root", str(cache))
    train = json.loads((entry_of(cache, "train", out) / "summary.json").read_text())
    depth = json.loads((entry_of(cache, "evaluate-depth", out) / "summary.json").read_text())
    return {"probe": train.get("probe") or {}, "depth": depth, "seconds": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-m", "--manifest", type=Path, default=ROOT / "manifests/synthetic-demo.yaml")
    ap.add_argument("--seeds", type=int, default=4, help="seed offsets 0 .. N-1")
    ap.add_argument("--cache-root", type=Path, default=None, help="default: a temporary folder")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="train param override")
    args = ap.parse_args()
    sets = {k: yaml.safe_load(v) for k, v in (s.split("=", 1) for s in args.set)}
    manifest = yaml.safe_load(args.manifest.read_text())
    print(f"machine: {cpu_model()}, {cores()}; manifest {args.manifest.name}, train overrides {sets or 'none'}")
    print(f"{'offset':>6} " + " ".join(f"{t + ' init->final':>22}" for t in TERMS)
          + f" {'AbsRel trained/untr.':>21} {'beats':>6} {'const.':>7} {'beats':>6} {'s':>5}")
    with tempfile.TemporaryDirectory() as tmp:
        cache = args.cache_root or Path(tmp) / "cache"
        for offset in range(args.seeds):
            r = one_run(manifest, Path(tmp), cache, offset, sets)
            p, models = r["probe"], r["depth"]["models"]
            cells = [f"{p['initial'][t]:>9.3f} -> {p['final'][t]:<8.3f}"
                     f"{'v' if p['final'][t] < p['initial'][t] else '^'}" if p else f"{'-':>22}" for t in TERMS]
            wins = sum(bool(v) for v in r["depth"].get("trained_beats_untrained", {}).values())
            const = sum(bool(v) for v in r["depth"].get("trained_beats_constant", {}).values())
            absrel = f"{models['trained']['all']['abs_rel']:.3f} / {models['untrained']['all']['abs_rel']:.3f}"
            c = models.get("constant", {}).get("all")
            c_rel = f"{c['abs_rel']:.3f}" if c else "-"
            print(f"{offset:>6} " + " ".join(cells) + f" {absrel:>21} {wins:>4}/7 {c_rel:>7} {const:>4}/7"
                  f" {r['seconds']:>5.0f}", flush=True)
    print("v: the probe's final value is lower than its initial one; ^: it is not; beats: of the 7 depth "
          "metrics, how many the trained net is better on than the untrained net / a constant depth (const.: "
          "its AbsRel, median-scaled)")


if __name__ == "__main__":
    main()
