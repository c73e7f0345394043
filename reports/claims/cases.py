"""A claim and its cases: each case asks two one-sided questions, does the claim hold (✓), is it refuted (✗);
neither at the level ALPHA, after Holm's correction over the claim's cases, leaves it open (?). The claim's verdict
follows from its cases' marks. Why these tests: docs/method.md#how-the-claims-are-decided."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from harness.records import Stat
from reports.common import ALPHA, holm, paired  # noqa: F401 (paired: every claim pairs seeds with it)
from reports.markdown import p_text

REPRODUCED, PARTLY, NOT_REPRODUCED, INCONCLUSIVE, NO_DATA = ("reproduced", "partly", "not reproduced", "inconclusive",
                                                             "no data")
HELD, FAILED, OPEN = "✓", "✗", "?"
"""a case's marks: the claim holds, is refuted, neither is shown"""


@dataclass(frozen=True)
class Claim:
    id: str
    """C1 ... C7"""
    paper: str
    """what the paper states (C7, beyond the paper: what is tested)"""
    rule: str
    """how each case and the verdict are decided from the numbers"""
    units: str
    """the units of the numbers in its evidence"""
    evidence: tuple[str, ...]
    """our numbers, one line per env, setting or switch, each case marked ✓ (holds), ✗ (refuted) or ? (neither)"""
    verdict: str
    """reproduced (every case holds), partly (some hold, some are refuted), not reproduced (some refuted, none
    hold), inconclusive (none refuted, some not shown), or no data"""
    missing: str = ""
    """what data is missing and the command that makes it ('' when all is there)"""
    reason: str = ""
    """where the verdict is not 'reproduced': the cases refuted or open, and by how much, in words"""
    bounds: str = ""
    """the cases whose auto-tuned runs sat at a bound in most epochs ('' if none)"""


@dataclass
class Case:
    """One case: p that the claim holds, p that it is refuted, and in words why, if it does not hold."""

    p_for: float
    p_against: float
    refuted: str
    """the case in words where it is refuted"""
    open: str
    """... where neither is shown"""
    mark: str = OPEN
    held_p: float = 1.0
    """p_for, Holm-adjusted over the claim's cases"""
    refuted_p: float = 1.0
    """p_against, Holm-adjusted"""

    @property
    def p(self) -> str:
        """The adjusted p of its answer, of the refutation for ✗, else of the claim."""
        return f"p {p_text(self.refuted_p if self.mark == FAILED else self.held_p)}"


class Cases:
    """A claim's cases: added with their p-values, decided together (Holm over the cases), then the claim."""

    def __init__(self):
        self.cases: list[Case] = []

    def add(self, p_for: float, p_against: float, refuted: str, open_: str) -> Case:
        case = Case(float(np.nan_to_num(p_for, nan=1.0)), float(np.nan_to_num(p_against, nan=1.0)), refuted, open_)
        self.cases.append(case)
        return case

    def decide(self) -> None:
        if not self.cases:
            return
        held, held_p = holm([c.p_for for c in self.cases])
        refuted, refuted_p = holm([c.p_against for c in self.cases])
        for case, h, r, hp, rp in zip(self.cases, held, refuted, held_p, refuted_p):
            case.mark, case.held_p, case.refuted_p = HELD if h else FAILED if r else OPEN, hp, rp

    def claim(self, id_: str, paper: str, rule: str, units: str, evidence: list[str], missing: str = "",
              bounds: str = "") -> Claim:
        marks = [c.mark for c in self.cases]
        verdict = (NO_DATA if not marks else REPRODUCED if all(m == HELD for m in marks) else
                   PARTLY if HELD in marks and FAILED in marks else NOT_REPRODUCED if FAILED in marks else INCONCLUSIVE)
        parts = [_count(whys, len(marks), word) for whys, word in
                 (([c.refuted for c in self.cases if c.mark == FAILED], "refuted"),
                  ([c.open for c in self.cases if c.mark == OPEN], "open"))]
        return Claim(id_, paper, rule, units, tuple(evidence), verdict, missing, ". ".join(p for p in parts if p), bounds)


def _count(whys: list[str], total: int, word: str) -> str:
    return f"{len(whys)} of {total} cases {word}: {'; '.join(whys)}" if whys else ""


def one_sided(d, sign: int) -> tuple[float, float]:
    """p that the mean of the differences `d` is on `sign`'s side of 0 (a one-sample t test), and p that it is
    not. Differences without spread have no noise to tell them from: p is 0 or 1 by their value, a zero
    difference refuting the claim. Fewer than two decide nothing."""
    d = np.asarray(d, dtype=float)
    if len(d) < 2:
        return 1.0, 1.0
    if np.allclose(d, d[0], rtol=1e-9, atol=1e-12):
        return (0.0, 1.0) if sign * d[0] > 0 else (1.0, 0.0)
    side, other = ("greater", "less") if sign > 0 else ("less", "greater")
    return (float(stats.ttest_1samp(d, 0.0, alternative=side).pvalue),
            float(stats.ttest_1samp(d, 0.0, alternative=other).pvalue))


def mean_difference(d) -> str:
    """A mean difference and its standard error."""
    d = np.asarray(d, dtype=float)
    return f"{d.mean():+,.2f} (SE {stats.sem(d) if len(d) > 1 else float('nan'):,.2f})"


def mean_std_runs(stat: Stat, n: int, digits: int = 0, note: str = "") -> str:
    """`mean ± std (n=runs)` of the evidence, `note` after the runs inside the parentheses."""
    return f"{stat.mean:,.{digits}f} ± {stat.std:,.{digits}f} (n={n}{note})"
