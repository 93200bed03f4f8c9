"""The ablation manifest: variant expansion (derived manifests, shared cache keys, seeds, quick) and
its errors (``FILE:LINE: key.path: problem``, exit 2 from the CLI, no traceback)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from jdof_pipe.ablation import expand, load_ablation
from jdof_pipe.ablation.estimate import plan
from jdof_pipe.errors import UserError
from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = ROOT / "manifests/ablation-synthetic.yaml"
REG = Registry.from_entry_points()


def _study(path: Path = MANIFEST, quick: bool = False, only: tuple[str, ...] = ()):
    m = load_manifest(path, REG, cache_root=Path("/nonexistent-cache"))
    spec = load_ablation(path, REG)
    return m, spec, *expand(m, spec, REG, quick, only)


def _keys(run, stage: str) -> str:
    return resolve(run.manifest, REG, ["evaluate-depth", "evaluate-flow", "flow"])[stage].key


def test_the_bundled_study_has_the_papers_eight_rows_in_order() -> None:
    _, spec, _, every = _study()
    assert spec.budget(False).seeds == (0, 1, 2) and len(every) == 24  # each row over three seeds
    assert [r.seed_offset for r in every[:3]] == [0, 1, 2]
    runs = [r for r in every if r.seed_offset == 0]
    rows = [(r.row.kind, r.row.bilateral, r.row.min_area) for r in runs]
    assert rows == [("M", False, None), ("S", False, 1000), ("S", False, 3000), ("S", False, 5000),
                    ("M", True, None), ("S", True, 1000), ("S", True, 3000), ("S", True, 5000)]
    # T_R at the working size: min_area * (128 * 416) / (352 * 1216), e.g. 3000 -> 373.2 px
    assert runs[2].row.min_area_px == pytest.approx(3000 * 128 * 416 / (352 * 1216))
    assert runs[2].row.min_area_px == pytest.approx(373.206, abs=1e-3)
    assert spec.report_variant == "s-bie-3000"


def test_variants_share_everything_upstream_of_train_and_differ_in_train() -> None:
    m, _, _, every = _study()
    assert len({_keys(r, "train") for r in every}) == 24  # 8 variants x 3 seeds, all distinct
    runs = [r for r in every if r.seed_offset == 0]
    train = [_keys(r, "train") for r in runs]
    assert len(set(train)) == 8
    for stage in ("synth", "shard", "flow", "export-gt"):
        assert len({_keys(r, stage) for r in runs}) == 1, stage
    seg = {(r.row.min_area, r.row.bilateral): _keys(r, "segment") for r in runs if r.row.kind == "S"}
    assert seg[(3000, False)] == seg[(3000, True)] and len(set(seg.values())) == 3
    # the manifest's own train stage is the paper's method: the s-bie-3000 row reuses its entry
    assert resolve(m, REG, ["train"])["train"].key == train[6]
    # the M rows are the monodepth2 baseline without masks, with BiE on / off
    for r, bilateral in ((runs[0], False), (runs[4], True)):
        node = resolve(r.manifest, REG, ["train"])["train"]
        assert node.params["method"] == "monodepth2" and node.params["bilateral"] is bilateral
        assert "masks" not in node.inputs


def test_quick_overrides_the_shared_budget_and_keys() -> None:
    _, _, full_shared, full = _study()
    _, spec, shared, quick = _study(quick=True)
    assert shared.stage_params["synth"]["width"] == 192 and full_shared.stage_params["synth"]["width"] == 416
    assert shared.stage_params["train"]["max_steps_per_epoch"] == 1
    assert {_keys(r, "shard") for r in quick}.isdisjoint({_keys(r, "shard") for r in full})
    assert spec.budget(True).budget_minutes == 5 and spec.budget(False).budget_minutes == 150
    assert spec.budget(True).seeds == (0,) and len(quick) == 8  # the CI smoke run: one seed
    # plan without a built shard entry: (4 drives - 1 test) x (5 - 2) frames = 9 triplets, batch 2
    # -> 5 steps per epoch capped at 1, 2 epochs -> 2 steps per run
    p = plan(quick, shared, REG, spec.budget(True).estimate)
    assert (p.samples, p.exact) == (9, False) and set(p.steps.values()) == {2}
    est = spec.budget(True).estimate
    assert p.seconds["m-bie@seed0"] == pytest.approx(2 * est.step_seconds["monodepth2"] + est.overhead_seconds)
    # the paper method: + copy_seconds per masked copy; masks not built yet -> 1 copy assumed
    assert p.copies["s-bie-3000@seed0"] is None and "m-bie@seed0" not in p.copies
    assert p.seconds["s-bie-3000@seed0"] == pytest.approx(
        2 * (est.step_seconds["paper"] + est.copy_seconds) + est.overhead_seconds)


def _write(tmp_path: Path, edit) -> Path:
    data = yaml.safe_load(MANIFEST.read_text())
    edit(data["ablation"])
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_seeds_multiply_runs_and_only_filters(tmp_path: Path) -> None:
    path = _write(tmp_path, lambda a: a.update(seeds=[0, 3]))
    _, _, _, runs = _study(path)
    assert len(runs) == 16
    assert [r.manifest.stage_params["train"]["seed_offset"] for r in runs[:2]] == [0, 3]
    assert _keys(runs[0], "train") != _keys(runs[1], "train")
    _, _, _, some = _study(path, only=("m-bie", "s-bie-5000"))
    assert [r.name for r in some] == ["m-bie@seed0", "m-bie@seed3", "s-bie-5000@seed0", "s-bie-5000@seed3"]
    with pytest.raises(UserError, match="no variant 'nope'"):
        _study(path, only=("nope",))


def _set(path: list, value):
    def edit(a: dict) -> None:
        node = a
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
    return edit


BAD = [
    (_set(["variants", 1, "train", "method"], "monodepth3"), "ablation.variants.1.train.method", "one of"),
    (_set(["variants", 2, "segment", "min_area"], -5), "ablation.variants.2.segment.min_area", ">= 0"),
    (_set(["variants", 0, "colour"], "red"), "ablation.variants.0.colour", "unknown key"),
    (_set(["variants", 0, "segment"], {"min_area": 1000}), "ablation.variants.0.segment", "no effect"),
    (_set(["variants", 3, "id"], "s-nobie-1000"), "ablation.variants.3.id", "duplicate variant id"),
    (_set(["variants", 3, "id"], "Bad Id"), "ablation.variants.3.id", "lower-case"),
    (_set(["report_variant"], "zzz"), "ablation.report_variant", "no variant 'zzz'"),
    (_set(["seeds"], 4), "ablation.seeds", "non-empty list"),
    (_set(["estimate", "step_seconds", "paper"], "fast"), "ablation.estimate.step_seconds.paper", "a number"),
    (_set(["quick", "stages", "trian"], {"params": {}}), "ablation.quick.stages.trian", "unknown stage"),
    (_set(["quick", "stages", "train", "params", "epochs"], 1.5), "ablation.quick.stages.train.params.epochs", "int"),
]


@pytest.mark.parametrize("edit, key, problem", BAD, ids=[b[1] + ":" + b[2] for b in BAD])
def test_bad_ablation_sections_name_file_line_and_key(tmp_path: Path, edit, key: str, problem: str) -> None:
    path = _write(tmp_path, edit)
    with pytest.raises(UserError) as info:
        load_ablation(path, REG)
    msg = str(info.value)
    assert msg.startswith(f"{path}:") and f": {key}: " in msg and problem in msg, msg
    line = int(msg.split(":")[1])
    last = key.split(".")[-1]
    text = path.read_text().splitlines()[line - 1]
    assert last in text or last.isdigit(), (line, text)  # the line of the offending key


def test_missing_estimate_and_missing_section(tmp_path: Path) -> None:
    path = _write(tmp_path, lambda a: a.pop("estimate"))
    with pytest.raises(UserError, match="missing key 'estimate'"):
        load_ablation(path, REG)
    plain = tmp_path / "plain.yaml"
    plain.write_text((ROOT / "manifests/synthetic-demo.yaml").read_text())
    with pytest.raises(UserError, match="no 'ablation:' section"):
        load_ablation(plain, REG)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "jdof_pipe.cli.main", *args], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)


def test_cli_validates_the_manifest_and_exits_2_on_a_bad_study(tmp_path: Path) -> None:
    assert _cli("validate", str(MANIFEST)).returncode == 0  # `ablation:` is an allowed top-level key
    bad = _write(tmp_path, _set(["variants", 1, "train", "method"], "monodepth3"))
    res = _cli("ablation", "-m", str(bad), "--dry-run", "--cache-root", str(tmp_path / "c"))
    assert res.returncode == 2
    assert res.stderr.startswith(f"error: {bad}:") and "ablation.variants.1.train.method" in res.stderr
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1
    val = _cli("validate", str(bad))  # `validate` checks the study's section too
    assert val.returncode == 2 and val.stderr == res.stderr
    dry = _cli("ablation", "-m", str(MANIFEST), "--dry-run", "--quick", "--cache-root", str(tmp_path / "c"))
    assert dry.returncode == 0, dry.stderr
    assert dry.stdout.count("@seed0") == 8 and "within the 5 min budget" in dry.stdout
    assert not (tmp_path / "c").exists()  # a dry run builds nothing


def test_report_ablation_param_is_keyed_by_content_and_checked(tmp_path: Path) -> None:
    data = yaml.safe_load(MANIFEST.read_text())
    data.pop("ablation")
    data["stages"]["report"]["params"]["ablation"] = "study.json"  # relative to the manifest's folder
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(UserError, match=r"m\.yaml:\d+: stages\.report\.params\.ablation: no such file"):
        resolve(load_manifest(path, REG, cache_root=tmp_path / "c"), REG, ["report"])
    keys = []
    for content in ('{"generated_by": "jdof-pipe ablation", "n": 1}', '{"generated_by": "jdof-pipe ablation", "n": 2}'):
        (tmp_path / "study.json").write_text(content)
        keys.append(resolve(load_manifest(path, REG, cache_root=tmp_path / "c"), REG, ["report"])["report"].key)
    assert keys[0] != keys[1]
    data["stages"]["report"]["params"].pop("ablation")
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    plain = resolve(load_manifest(path, REG, cache_root=tmp_path / "c"), REG, ["report"])["report"].key
    assert plain not in keys
