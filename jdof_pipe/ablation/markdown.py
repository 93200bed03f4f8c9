"""``docs/ABLATION.md``: the study's record, generated from its results (never edited by hand)."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

from jdof_pipe.ablation.table import COLUMNS, TableRow, abs_rel_by_key, spread_by_key, table_rows
from jdof_pipe.ablation.verdict import Check, ordering_checks, overall

FMT = {"fl_all": ".2f", "epe": ".3f"}


def _cell(v: float | None, key: str) -> str:
    return "-" if v is None else f"{v:{FMT.get(key, '.4f')}}"


def markdown_table(rows: Sequence[TableRow], timing: bool = True) -> list[str]:
    """The table in the paper's layout plus static / dynamic AbsRel, EPE, Fl-all (and run times)."""
    head = ["Method", "T_R (px here)"] + [name for _, name in COLUMNS] + (["train s", "steps"] if timing else [])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        t_r = "-"
        if r.key is not None and r.key[2] is not None:
            px = r.extra.get("min_area_px")
            t_r = f"{r.key[2]}" + (f" ({px:.0f})" if px is not None else "")
        label = r.label + (f" (n={r.seeds}, std {r.abs_rel_std:.4f})" if r.abs_rel_std is not None else "")
        if r.group == "paper":
            label = f"*{label}*"
        cells = [label, t_r] + [_cell(r.values.get(k), k) for k, _ in COLUMNS]
        if timing:
            cells += ([f"{r.extra['train_seconds']:.0f}", str(r.extra["steps"])] if r.group == "ours" else ["", ""])
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def verdict_lines(checks: Sequence[Check]) -> list[str]:
    out = [overall(checks), ""]
    for i, ch in enumerate(checks, 1):
        out.append(f"{i}. **{ch.claim}**: {ch.summary()}.")
        for c in ch.comparisons:
            if c.ours is None:
                continue
            mark = "yes" if c.holds else "NO"
            paper = f"; paper {c.paper[0]:.3f} vs {c.paper[1]:.3f} ({c.paper_change_pct:+.2f} %)" if c.paper else ""
            noisy = (" (within the seed spread)" if c.within_spread else "") + (" (negligible)" if c.negligible else "")
            out.append(f"   - {c.text()}: {c.ours[0]:.4f} vs {c.ours[1]:.4f} ({c.change_pct:+.2f} %) "
                       f"{mark}{noisy}{paper}")
    return out


REFERENCES = {"untrained": "the untrained network", "constant": "a constant depth (median-scaled)"}


def unbeaten(results: Mapping[str, Any], rows: Sequence[TableRow]) -> dict[str, tuple[float, list[str], int]]:
    """``{reference: (its AbsRel, the variants that do not beat it, how many variants)}`` for each of
    :data:`REFERENCES` the study measured."""
    ours = [r for r in rows if r.group == "ours" and r.values.get("abs_rel") is not None]
    out = {}
    for name in REFERENCES:
        base = results.get("baselines", {}).get(name)
        ref = (base or {}).get("depth", {}).get("all") if base else None
        if ref:
            worse = [r.label + (f" {r.key[2]}" if r.key and r.key[2] else "") for r in ours
                     if r.values["abs_rel"] >= ref["abs_rel"]]  # type: ignore[operator]
            out[name] = (float(ref["abs_rel"]), worse, len(ours))
    return out


def reference_lines(refs: Mapping[str, tuple[float, list[str], int]]) -> list[str]:
    """A paragraph per reference (:func:`unbeaten`): every variant beats it, or a **Caution** naming those
    that do not."""
    out = []
    for name, (abs_rel, worse, n) in refs.items():
        what = REFERENCES[name]
        if not worse:
            out.append(f"Every variant beats {what} on AbsRel ({abs_rel:.4f}).")
            continue
        verb = "does" if len(worse) == 1 else "do"
        out.append(f"**Caution**: {len(worse)} of {n} variants {verb} not beat {what} on AbsRel "
                   f"({abs_rel:.4f}): {', '.join(worse)}. Where training has not beaten it, the ordering "
                   "of the rows measures noise, not the method.")
    return [x for line in out for x in (line, "")][:-1]


def _setup(results: Mapping[str, Any]) -> list[str]:
    m, b, p = results["machine"], results["budget"], results["protocol"]
    w, h = results["working_size"]
    train = b["train"]
    steps = train.get("max_steps_per_epoch")
    runs = sum(r["train_seconds"] + r["eval_seconds"] for v in results["variants"] for r in v["runs"])
    built = results["shared"]["seconds"] + runs
    return [
        f"- manifest: `{results['manifest']}`{' with `--quick`' if results['quick'] else ''}; "
        f"manifest seed {results['seed']}, train `seed_offset` {', '.join(map(str, results['seeds']))} "
        "(the same seeds for every variant)",
        f"- data: the synthetic world at {w}x{h}, {results['samples']} training triplets; depth on "
        f"{p['depth_frames']} frames ({p['depth']['name']} protocol, {p['gt_protocol']} GT, median scaling "
        f"{'on' if p['depth']['median_scaling'] else 'off'}); flow on {p['flow_pairs']} Flow-2015-layout pairs",
        f"- budget per run: {train['epochs']} epochs x {'all' if steps is None else f'<= {steps}'} steps of batch "
        f"{train['batch_size']}; lr depth {train['lr_depth']:g}, pose {train['lr_pose']:g}, flow {train['lr_flow']:g}; "
        f"mask refresh every {train['refresh_every']} epochs; nets `{train['models']}`",
        f"- T_R: min_area in px at 352x1216, scaled with the image area to {w}x{h} (the px in brackets)",
        f"- machine: {m['cpu']}, {m['cores']} cores ({m['usable_cores']} usable), torch {m['torch']} with "
        f"{m['torch_threads']} threads, Python {m['python']}"
        + (f"; load average {' / '.join(map(str, m['load_average']))} (1 / 5 / 15 min) when the study ended"
           if m.get("load_average") else ""),
        f"- time: {built / 60:.1f} min to build, as recorded in the cache entries (shared stages "
        f"{results['shared']['seconds']:.0f} s, training and evaluation {runs:.0f} s); this invocation "
        f"{results['total_seconds'] / 60:.1f} min wall (less when entries were cached); estimated "
        f"{results['estimate_seconds'] / 60:.1f} min, budget {results['budget_minutes']:g} min",
    ]


def runs_lines(results: Mapping[str, Any]) -> list[str]:
    """The per-run table: entries, steps, mask copies and the time each part took."""
    lines = ["## Runs", "", "| variant | seed_offset | train entry | steps | copies/sample | s/step | train s | "
             "eval s | wall s |", "|---|---|---|---|---|---|---|---|---|"]
    for v in results["variants"]:
        for r in v["runs"]:
            sps = "-" if r["seconds_per_step"] is None else f"{r['seconds_per_step']:.2f}"
            copies = "-" if r.get("mean_copies") is None else f"{r['mean_copies']:.2f}"
            lines.append(f"| {v['id']} | {r['seed_offset']} | `{r['entries']['train']}` | {r['steps']} | {copies} | "
                         f"{sps} | {r['train_seconds']:.0f} | {r['eval_seconds']:.0f} | {r['wall_seconds']:.0f} |")
    return lines + ["", "copies/sample: masked copies (k + 1 regions) per sample, the mean over the run's steps (the "
                    "paper method's cost grows with it). train s / eval s: the build time recorded in the cache "
                    "entries (also when a rerun found them cached); wall s: this invocation (0 when cached)."]


def render_markdown(results: Mapping[str, Any], command: str, report: str | None = None) -> str:
    """The whole document."""
    rows = table_rows(results)
    checks = ordering_checks(abs_rel_by_key(rows, "ours"), abs_rel_by_key(rows, "paper"), spread_by_key(rows))
    quick = results["quick"]
    lines = ["# Ablation: M / S, with and without BiE, T_R (synthetic world)", "",
             f"Generated by `{command}` on {results['started']}: do not edit; rerun the command to refresh it.", ""]
    if quick:
        lines += ["> **QUICK SMOKE RUN** (`--quick`): tiny images and a few optimiser steps. These numbers check "
                  "that the study runs end to end; they say nothing about the method. The full study is "
                  f"`jdof-pipe ablation -m {results['manifest']}`.", ""]
    refs = unbeaten(results, rows)
    caution = reference_lines(refs)
    missed = [REFERENCES[n] for n, (_, worse, _) in refs.items() if worse]
    verdict = overall(checks) + (f" Training did not beat {' nor '.join(missed)} in every variant (see below)."
                                 if missed else "")
    lines += [f"**Verdict** ({'quick run' if quick else 'full study'}): {verdict}", "",
              "## Setup", "", *_setup(results), "", "## Results", "",
              "Rows in the paper's order (Table 1); the paper's KITTI rows (italic) are a reference for the layout "
              "and the ordering only: the synthetic world's numbers are not comparable to them. Errors: lower is "
              "better; d1-d3: higher is better. AbsRel static / dynamic: pixels off / on moving objects (exact GT "
              "masks). EPE / Fl-all: the FlowNet on the Flow-2015-layout pairs, all pixels with GT.", "",
              *markdown_table(rows), "", "## Does the paper's ordering hold here?", "",
              *verdict_lines(checks), "", *caution, ""]
    lines += runs_lines(results)
    if report:
        lines += ["", f"HTML report of the study (table + the `{results['report_variant']}` run's pictures): "
                  f"`{report}`"]
    return "\n".join(lines) + "\n"
