"""Does the paper's ordering hold? Four claims of Table 1, checked on AbsRel.

1. segmentation beats Monodepth2: every S row < the M row with the same BiE setting;
2. BiE helps: every row with BiE < the same row without;
3. T_R = 3000 is the best minimum area: within each BiE setting, S 3000 < S at every other T_R;
4. S with BiE at T_R = 3000 is the best row of all.

A comparison "a < b" reports the relative change ``(a - b) / b`` in percent (negative: the
expected-better row is better) for the study and for the paper's own numbers. With several seeds,
a comparison whose difference is smaller than the two rows' seed spreads added is flagged; so is
one whose AbsRel differs by under ``NEGLIGIBLE_PCT`` percent (with one seed, no spread is known).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

from jdof_pipe.ablation.paper import row_label
from jdof_pipe.ablation.table import Key

BEST_MIN_AREA = 3000  # the paper's choice
NEGLIGIBLE_PCT = 1.0  # |relative AbsRel change| under this: flagged as negligible


@dataclass(frozen=True)
class Comparison:
    """Expected: AbsRel of ``better`` < AbsRel of ``worse``."""

    better: Key
    worse: Key
    ours: tuple[float, float] | None
    paper: tuple[float, float] | None
    spread: float | None = None  # std(better) + std(worse), with several seeds

    @property
    def holds(self) -> bool | None:
        return None if self.ours is None else self.ours[0] < self.ours[1]

    @property
    def change_pct(self) -> float | None:
        return None if self.ours is None else _pct(*self.ours)

    @property
    def paper_change_pct(self) -> float | None:
        return None if self.paper is None else _pct(*self.paper)

    @property
    def within_spread(self) -> bool | None:
        if self.ours is None or self.spread is None:
            return None
        return abs(self.ours[0] - self.ours[1]) < self.spread

    @property
    def negligible(self) -> bool:
        pct = self.change_pct
        return pct is not None and abs(pct) < NEGLIGIBLE_PCT

    def text(self) -> str:
        return f"{row_label(*self.better)} vs {row_label(*self.worse)}"


def _pct(a: float, b: float) -> float:
    return 100.0 * (a - b) / b if b else float("nan")


def _mean(values: Sequence[float]) -> float | None:
    return sum(values) / len(values) if values else None


@dataclass(frozen=True)
class Check:
    claim: str
    comparisons: tuple[Comparison, ...]

    @property
    def measured(self) -> list[Comparison]:
        return [c for c in self.comparisons if c.ours is not None]

    @property
    def holds(self) -> bool | None:
        """True / False over the measured comparisons; None when none was measured."""
        m = self.measured
        return all(c.holds for c in m) if m else None

    @property
    def mean_change_pct(self) -> float | None:
        return _mean([c.change_pct for c in self.measured])  # type: ignore[misc]

    @property
    def paper_mean_change_pct(self) -> float | None:
        return _mean([c.paper_change_pct for c in self.comparisons if c.paper is not None])  # type: ignore[misc]

    def summary(self) -> str:
        """E.g. ``holds (4 of 4 comparisons; AbsRel -12.3 % on average, paper -15.5 %)``."""
        m = self.measured
        if not m:
            return "not measured (rows missing)"
        won = sum(bool(c.holds) for c in m)
        word = "holds" if won == len(m) else ("partly holds" if won else "does not hold")
        paper = self.paper_mean_change_pct
        noisy = sum(bool(c.within_spread) for c in m)
        small = sum(c.negligible for c in m)
        return (f"{word} ({won} of {len(m)} comparisons; AbsRel {self.mean_change_pct:+.2f} % on average"
                + (f", paper {paper:+.1f} %" if paper is not None else "")
                + (f"; {noisy} within the seed spread" if noisy else "")
                + (f"; {small} under {NEGLIGIBLE_PCT:g} %" if small else "") + ")")


def _cmp(better: Key, worse: Key, ours: Mapping[Key, float], paper: Mapping[Key, float],
         spread: Mapping[Key, float]) -> Comparison:
    pair = (ours[better], ours[worse]) if better in ours and worse in ours else None
    ref = (paper[better], paper[worse]) if better in paper and worse in paper else None
    s = spread[better] + spread[worse] if better in spread and worse in spread else None
    return Comparison(better, worse, pair, ref, s)


def ordering_checks(ours: Mapping[Key, float], paper: Mapping[Key, float],
                    spread: Mapping[Key, float] | None = None) -> list[Check]:
    """The four claims over the rows either table has (AbsRel by ``(kind, bilateral, min_area)``)."""
    spread = spread or {}
    keys = sorted(set(ours) | set(paper), key=lambda k: (k[1], k[0] != "M", k[2] or 0))
    s_keys = [k for k in keys if k[0] == "S"]

    def c(better: Key, worse: Key) -> Comparison:
        return _cmp(better, worse, ours, paper, spread)

    seg = [c(k, ("M", k[1], None)) for k in s_keys if ("M", k[1], None) in keys]
    bie = [c((k[0], True, k[2]), k) for k in keys if not k[1] and (k[0], True, k[2]) in keys]
    t_r = [c(("S", b, BEST_MIN_AREA), k) for b in (False, True) for k in s_keys
           if k[1] == b and k[2] != BEST_MIN_AREA and ("S", b, BEST_MIN_AREA) in keys]
    best = ("S", True, BEST_MIN_AREA)
    top = [c(best, k) for k in keys if k != best] if best in keys else []
    return [Check("segmentation (S) beats Monodepth2 (M) at the same BiE setting", tuple(seg)),
            Check("the bilateral error (BiE) improves every row", tuple(bie)),
            Check(f"T_R = {BEST_MIN_AREA} is the best minimum area at either BiE setting", tuple(t_r)),
            Check(f"S with BiE at T_R = {BEST_MIN_AREA} is the best row", tuple(top))]


def overall(checks: Sequence[Check]) -> str:
    """One or two sentences over the claims."""
    measured = [ch for ch in checks if ch.holds is not None]
    held = sum(bool(ch.holds) for ch in measured)
    if not measured:
        return "The paper's ordering could not be checked: the study has none of the rows it compares."
    if held == len(measured):
        text = f"The paper's ordering holds here: all {held} claims checked hold on AbsRel."
    elif held == 0:
        text = f"The paper's ordering does not hold here: none of the {len(measured)} claims checked holds on AbsRel."
    else:
        text = (f"The paper's ordering holds only in part here: {held} of {len(measured)} claims hold on AbsRel "
                f"({', '.join(ch.claim for ch in measured if not ch.holds)}: not).")
    pairs = {(c.better, c.worse): c for ch in measured for c in ch.measured}
    small = sum(c.negligible for c in pairs.values())
    if small == len(pairs):
        return (f"The paper's ordering cannot be told here: all {small} row pairs compared differ by under "
                f"{NEGLIGIBLE_PCT:g} % AbsRel ({held} of {len(measured)} claims hold nominally).")
    if small:
        text += (f" {small} of the {len(pairs)} row pairs compared differ by under {NEGLIGIBLE_PCT:g} % AbsRel: "
                 "too close to call without more seeds.")
    return text
