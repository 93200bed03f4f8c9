"""How well ``plan --estimate`` projects: timings of a 5-part run of the synthetic pipeline predict a
20-part run (4x the drives), stage by stage (shard, flow, segment), on one CPU.

    python benchmarks/estimate.py [--cache-root DIR] [--width 416 --height 128] [--per-part 20]

Runs ``synth -> shard -> flow -> segment`` for the small world as a SLURM array would (one
``run STAGE --shard-index i --num-shards 5`` process per part, one after the other), asks ``plan
--estimate --nodes 1 --cpus-per-node 1`` what the large world will take, then runs the large world
the same way (20 processes per stage). It prints the
predicted and the measured wall seconds (the parts' and the finalize step's recorded timings) and
their ratio, beside the machine. Issue 21 asks for the prediction within 25 %.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _cli import cli  # noqa: E402
from _machine import cores, cpu_model  # noqa: E402

STAGES = ("shard", "flow", "segment")


def manifest(folder: Path, drives: int, width: int, height: int, per_part: int) -> Path:
    body = {"name": f"estimate-{drives}", "seed": 0, "workers": 1, "datasets": {"synthetic": {"format": "synth"}},
            "stages": {"synth": {"params": {"width": width, "height": height, "drives": drives + 1,
                                            "frames_per_drive": 12, "test_drives": 1, "flow2015_pairs": 0,
                                            "cityscapes_sequences": 0}},
                       "shard": {"params": {"dataset": "synthetic", "split": "demo/train_files.txt",
                                            "width": width, "height": height, "samples_per_shard": per_part}},
                       "flow": {"params": {"source": "dis", "dis_preset": "medium"}},
                       "segment": {"params": {"mode": "paper"}}}}
    path = folder / f"m{drives}.yaml"
    path.write_text(yaml.safe_dump(body))
    return path


def as_array(manifest_path: Path, cache: Path, n: int) -> None:
    """Build synth, then each of shard, flow, segment as a SLURM array would: one process per part."""
    cli("run", "synth", "-m", str(manifest_path), "--cache-root", str(cache), "--workers", "1")
    for stage in STAGES:
        for i in range(n):
            cli("run", stage, "-m", str(manifest_path), "--cache-root", str(cache), "--shard-index", str(i),
                "--num-shards", str(n))


def measured(cache: Path, plan_rows: list[dict]) -> dict[str, float]:
    """Each stage's part + finalize wall seconds, from its markers."""
    out = {}
    for row in plan_rows:
        if row["stage"] in STAGES:
            parts = Path(row["path"]) / "parts"
            out[row["stage"]] = sum(json.loads(p.read_text())["seconds"] for p in parts.glob("*.json"))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache-root", type=Path, default=None, help="default: a temporary folder")
    ap.add_argument("--width", type=int, default=416)
    ap.add_argument("--height", type=int, default=128)
    ap.add_argument("--per-part", type=int, default=10, help="triplets per shard part")
    a = ap.parse_args()
    frames = 12  # per drive: 10 training triplets
    small_drives, large_drives = -(-5 * a.per_part // (frames - 2)), -(-20 * a.per_part // (frames - 2))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        cache = a.cache_root or folder / "cache"
        small = manifest(folder, small_drives, a.width, a.height, a.per_part)
        large = manifest(folder, large_drives, a.width, a.height, a.per_part)
        as_array(small, cache, 5)
        cli("run", "synth", "-m", str(large), "--cache-root", str(cache), "--workers", "1")
        plan = json.loads(cli("plan", "-m", str(large), "--cache-root", str(cache), "--estimate", "--nodes", "1",
                              "--cpus-per-node", "1", "--json"))["stages"]
        as_array(large, cache, 20)
        actual = measured(cache, plan)
    print(f"machine: {cpu_model()}, {cores()}; {a.width}x{a.height}, {a.per_part} triplets per part, "
          "one process per part")
    print(f"{'stage':<10}{'parts':>7}{'measured from':>16}{'predicted s':>13}{'measured s':>12}{'ratio':>8}")
    worst, total_pred, total_meas = 0.0, 0.0, 0.0
    for row in plan:
        if row["stage"] not in STAGES:
            continue
        e = row["estimate"]
        ratio = e["wall_seconds"] / actual[row["stage"]]
        worst = max(worst, abs(ratio - 1.0))
        total_pred, total_meas = total_pred + e["wall_seconds"], total_meas + actual[row["stage"]]
        print(f"{row['stage']:<10}{e['units']:>7}{e['measured_units']:>10} parts{e['wall_seconds']:>13.1f}"
              f"{actual[row['stage']]:>12.1f}{ratio:>8.2f}")
    print(f"{'all three':<10}{'':>7}{'':>16}{total_pred:>13.1f}{total_meas:>12.1f}{total_pred / total_meas:>8.2f}")
    print(f"the run's time: error {abs(total_pred / total_meas - 1):.0%}; worst stage {worst:.0%} "
          "(issue 21 asks <= 25 %)")


if __name__ == "__main__":
    main()
