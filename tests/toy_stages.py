"""Two tiny stages for runner tests: ``count`` (parts write numbers) -> ``total`` (sums them)."""

from __future__ import annotations

import json
import time

from jdof_pipe.stage import Context, Param, PartWriter, Stage


def _count_parts(ctx: Context) -> list[str]:
    return [f"{i:03d}" for i in range(ctx.params["n"])]


def _count_part(ctx: Context, part: str, w: PartWriter) -> None:
    time.sleep(ctx.params["sleep"])
    w.path(f"numbers/{part}.json").write_text(json.dumps({"part": part, "value": int(part) * ctx.params["scale"]}))


def _count_final(ctx: Context, w: PartWriter) -> None:
    total = sum(json.loads(ctx.entry.file(f"numbers/{p}.json").read_text())["value"] for p in ctx.entry.parts())
    w.path("sum.json").write_text(json.dumps({"sum": total}))


COUNT = Stage(
    name="count", version="1", doc="writes one number per part",
    params={"n": Param(4, int, "parts"), "scale": Param(1, int, "multiplier"), "sleep": Param(0.0, float, "s")},
    outputs=["numbers/*.json", "sum.json"], parts=_count_parts, run_part=_count_part, finalize=_count_final,
)


def _total_part(ctx: Context, part: str, w: PartWriter) -> None:
    upstream = json.loads(ctx.inputs["numbers"].file("sum.json").read_text())["sum"]
    w.path("total.json").write_text(json.dumps({"total": upstream + ctx.params["offset"]}))


TOTAL = Stage(
    name="total", version="1", doc="adds an offset to count's sum",
    params={"offset": Param(0, int, "added")}, outputs=["total.json"],
    parts=lambda ctx: ["all"], run_part=_total_part, inputs={"numbers": "count"}, sharded=False,
)
