"""Cache keys change when params, inputs or the code version change, and only then."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import yaml

from jdof_pipe.manifest import load_manifest
from jdof_pipe.registry import Registry
from jdof_pipe.resolve import resolve
from jdof_pipe.runner import run
from jdof_pipe.stage import Context, PartWriter, Stage
from tests.toy_stages import COUNT, TOTAL


def _keys(tmp_path: Path, stages_section: dict, count=COUNT, total=TOTAL, seed: int = 0) -> dict[str, str]:
    m = tmp_path / "m.yaml"
    m.write_text(yaml.safe_dump({"cache_root": "cache", "seed": seed, "stages": stages_section}))
    reg = Registry({"count": count, "total": total})
    return {n: node.key for n, node in resolve(load_manifest(m, reg), reg).items()}


def test_same_inputs_same_key(tmp_path: Path) -> None:
    a = _keys(tmp_path, {"total": {}})
    b = _keys(tmp_path, {"total": {"params": {"offset": 0}}})  # explicit default == implicit
    assert a == b and set(a) == {"count", "total"}


def test_param_change_changes_stage_and_downstream(tmp_path: Path) -> None:
    base = _keys(tmp_path, {"total": {}})
    changed = _keys(tmp_path, {"total": {}, "count": {"params": {"scale": 2}}})
    assert changed["count"] != base["count"]
    assert changed["total"] != base["total"]  # the input key changed


def test_downstream_param_leaves_upstream_key(tmp_path: Path) -> None:
    base = _keys(tmp_path, {"total": {}})
    changed = _keys(tmp_path, {"total": {"params": {"offset": 5}}})
    assert changed["count"] == base["count"] and changed["total"] != base["total"]


def test_code_version_changes_key(tmp_path: Path) -> None:
    base = _keys(tmp_path, {"total": {}})
    bumped = _keys(tmp_path, {"total": {}}, count=dataclasses.replace(COUNT, version="2"))
    assert bumped["count"] != base["count"] and bumped["total"] != base["total"]


def test_resources_do_not_change_key(tmp_path: Path) -> None:
    base = _keys(tmp_path, {"total": {}})
    other = _keys(tmp_path, {"total": {"resources": {"cpus": 8, "mem": "64G"}}})
    assert other == base


def test_seed_changes_the_seeded_stage_and_downstream_only(tmp_path: Path) -> None:
    seeded = dataclasses.replace(COUNT, seeded=True)
    a, b = (_keys(tmp_path, {"total": {}}, count=seeded, seed=s) for s in (0, 1))
    assert a["count"] != b["count"] and a["total"] != b["total"]  # total: its input key changed
    a, b = (_keys(tmp_path, {"total": {}}, total=dataclasses.replace(TOTAL, seeded=True), seed=s) for s in (0, 1))
    assert a["count"] == b["count"] and a["total"] != b["total"]
    assert _keys(tmp_path, {"total": {}}, seed=0) == _keys(tmp_path, {"total": {}}, seed=1)  # none seeded


def _seed_part(ctx: Context, part: str, w: PartWriter) -> None:
    rng = np.random.default_rng(ctx.seed)  # how stages draw: from the context's seed
    w.path("seed.json").write_text(json.dumps({"ctx": ctx.seed, "draw": int(rng.integers(1 << 30))}))


SEEDS = Stage(name="seeds", version="1", doc="writes the seed it sees", params={}, outputs=["seed.json"],
              parts=lambda ctx: ["all"], run_part=_seed_part, sharded=False)


def test_only_a_seeded_stage_sees_the_manifest_seed(tmp_path: Path) -> None:
    # an unseeded stage's key lacks the seed, so it runs with seed 0: two manifests that differ only
    # in their seed give it the same key and the same content
    def seen(stage: Stage, seed: int) -> dict:
        m = tmp_path / f"{stage.seeded}-{seed}.yaml"
        m.write_text(yaml.safe_dump({"cache_root": f"cache-{stage.seeded}-{seed}", "seed": seed,
                                     "deterministic": True, "stages": {"seeds": {}}}))
        reg = Registry({"seeds": stage})
        man = load_manifest(m, reg)
        run(man, reg, ["seeds"], workers=1, echo=lambda _: None)
        return json.loads(resolve(man, reg)["seeds"].entry.file("seed.json").read_text())

    plain = [seen(SEEDS, s) for s in (0, 7)]
    assert plain[0] == plain[1] and plain[0]["ctx"] == 0
    seeded = [seen(dataclasses.replace(SEEDS, seeded=True), s) for s in (0, 7)]
    assert [d["ctx"] for d in seeded] == [0, 7] and seeded[0]["draw"] != seeded[1]["draw"]
    assert seeded[0] == plain[0]


def test_the_stages_that_draw_random_numbers_are_seeded() -> None:
    # the synthetic world, initial weights and sample order, the evaluations' untrained reference nets
    reg = Registry.from_entry_points()
    assert {n for n in reg.names() if reg.get(n).seeded} == {
        "synth", "flow-pretrain", "train", "train-baseline", "evaluate-depth", "evaluate-flow"}


def test_a_new_manifest_seed_builds_a_new_synthetic_world(tmp_path: Path) -> None:
    # the bug this guards against: the seed was not in synth's key, so a manifest with another seed
    # reused the old world
    reg = Registry.from_entry_points()
    tiny = {"width": 64, "height": 32, "drives": 1, "frames_per_drive": 3, "test_drives": 0,
            "flow2015_pairs": 0, "cityscapes_sequences": 0}
    roots = []
    for seed in (0, 1):
        m = tmp_path / f"s{seed}.yaml"
        m.write_text(yaml.safe_dump({"cache_root": "cache", "seed": seed, "stages": {"synth": {"params": tiny}}}))
        man = load_manifest(m, reg)
        run(man, reg, ["synth"], workers=1, echo=lambda _: None)
        roots.append(resolve(man, reg)["synth"].entry.path)
    assert roots[0] != roots[1] and roots[0].parent == roots[1].parent
    assert [json.loads((r / "synth.json").read_text())["seed"] for r in roots] == [0, 1]
    frames = [sorted(r.glob("*/*_sync/image_02/data/*.png"))[0].read_bytes() for r in roots]
    assert frames[0] != frames[1]
