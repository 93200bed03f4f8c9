"""Depth on moving objects: the paper's method against monodepth2 over several training seeds.

Runs the demo manifest (default ``manifests/synthetic-demo.yaml``: the paper method as ``train``,
monodepth2 as ``train-baseline`` at the same budget on the same shards, evaluated on the held-out
test drives) once per seed offset ``0 .. N-1`` (both trainings get ``seed_offset``: other initial
weights and sample order; the world, shards, flow and masks stay the same, so only the first run
builds them), reads evaluate-depth's summary.json and reports AbsRel over all, static and
moving-object pixels as mean ± std over the seeds, beside the machine.

    python benchmarks/dynamic_objects.py --seeds 3 --json dynamic.json [-m MANIFEST] [--cache-root DIR]
        [--set train.KEY=VALUE ...]

``--json`` writes ``{"methods": {"paper"|"monodepth2"|"constant": {"abs_rel": {"all": [...],
"static": [...], "dynamic": [...]}}}, "seeds": [...], "machine": ..., "seconds": [...]}``, one value
per seed. ``--set train.lr_depth=5e-4`` overrides a stage param (YAML value) in every run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _cli import cli, entry_of  # noqa: E402
from _machine import cores, cpu_model  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODELS = {"paper": "trained", "monodepth2": "monodepth2", "constant": "constant"}  # method: summary row
PARTS = ("all", "static", "dynamic")


def one_seed(manifest: dict, folder: Path, cache: Path, offset: int, sets: dict[str, dict]) -> dict:
    """evaluate-depth's summary for this training seed offset (both trainings)."""
    body = json.loads(json.dumps(manifest))
    for stage, params in sets.items():
        body["stages"].setdefault(stage, {}).setdefault("params", {}).update(params)
    body["stages"]["train"].setdefault("params", {})["seed_offset"] = offset
    if "train-baseline" not in body["stages"]:
        raise SystemExit("the manifest has no train-baseline stage (the monodepth2 run to compare with)")
    path = folder / f"seed{offset}.yaml"
    path.write_text(yaml.safe_dump(body))
    out = cli("run", "evaluate-depth", "-m", str(path), "--cache-root", str(cache))
    return json.loads((entry_of(cache, "evaluate-depth", out) / "summary.json").read_text())


def collect(summaries: list[dict]) -> dict:
    """``{method: {"abs_rel": {part: [one value per seed]}}}`` from evaluate-depth summaries."""
    out: dict = {}
    for method, row in MODELS.items():
        per = {p: [s["models"][row][p]["abs_rel"] if s["models"].get(row, {}).get(p) else None for s in summaries]
               for p in PARTS}
        out[method] = {"abs_rel": per}
    return out


def _fmt(values: list) -> str:
    vals = [v for v in values if v is not None]
    if not vals:
        return "-"
    sd = statistics.stdev(vals) if len(vals) > 1 else 0.0
    return f"{statistics.mean(vals):.3f} ± {sd:.3f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-m", "--manifest", type=Path, default=ROOT / "manifests/synthetic-demo.yaml")
    ap.add_argument("--seeds", type=int, default=3, help="training seed offsets 0 .. N-1")
    ap.add_argument("--json", type=Path, default=None, help="write the per-seed values here")
    ap.add_argument("--cache-root", type=Path, default=None, help="default: a temporary folder")
    ap.add_argument("--set", action="append", default=[], metavar="STAGE.KEY=VALUE", help="stage param override")
    args = ap.parse_args()
    sets: dict[str, dict] = {}
    for item in args.set:
        name, value = item.split("=", 1)
        stage, key = name.split(".", 1)
        sets.setdefault(stage, {})[key] = yaml.safe_load(value)
    manifest = yaml.safe_load(args.manifest.read_text())
    machine = f"{cpu_model()}, {cores()}"
    print(f"machine: {machine}; manifest {args.manifest.name}; overrides {sets or 'none'}; seeds {args.seeds}")
    summaries, seconds = [], []
    with tempfile.TemporaryDirectory() as tmp:
        cache = args.cache_root or Path(tmp) / "cache"
        for offset in range(args.seeds):
            t0 = time.perf_counter()
            summaries.append(one_seed(manifest, Path(tmp), cache, offset, sets))
            seconds.append(time.perf_counter() - t0)
            m = summaries[-1]["models"]
            print(f"seed {offset}: " + "  ".join(
                f"{name} {m[row]['all']['abs_rel']:.3f}/{m[row]['static']['abs_rel']:.3f}/"
                f"{m[row]['dynamic']['abs_rel']:.3f}" for name, row in MODELS.items() if m.get(row, {}).get("dynamic"))
                + f"  ({seconds[-1]:.0f} s)", flush=True)
    result = collect(summaries)
    frames = summaries[0]["frames"] if summaries else 0
    print(f"\nAbsRel, mean ± std over {args.seeds} seeds, {frames} test frames (Eigen crop, median scaling)")
    print(f"{'method':<12} {'all':>15} {'static':>15} {'moving objects':>15}")
    for method, res in result.items():
        print(f"{method:<12} " + " ".join(f"{_fmt(res['abs_rel'][p]):>15}" for p in PARTS))
    paper, md2 = result["paper"]["abs_rel"]["dynamic"], result["monodepth2"]["abs_rel"]["dynamic"]
    if all(v is not None for v in paper + md2) and paper:
        ratio = statistics.mean(paper) / statistics.mean(md2)
        print(f"moving objects, paper / monodepth2: {ratio:.2f} (issue 18 asks <= 0.8)")
    if args.json:
        args.json.write_text(json.dumps({"methods": result, "seeds": list(range(args.seeds)), "frames": frames,
                                         "machine": machine, "seconds": seconds, "overrides": sets}, indent=1) + "\n")


if __name__ == "__main__":
    main()
