"""C3: Optuna's best ξ performs as well as Optuna's best fixed counts."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np
from statsmodels.stats.weightstats import DescrStatsW

from reports.claims.cases import ALPHA, Cases, Claim, mean_difference, mean_std_runs, p_text, paired
from reports.claims.evidence import BEST_FIXED, BEST_XI, Evidence, bound_note, bounds_text, by_seed

MARGIN = 0.10
"""the equivalence margin, a fraction of the best fixed counts' mean final image distance (the paper states none;
why a tenth: docs/method.md#how-the-claims-are-decided)"""
MARGIN_REASON = f"{MARGIN:.0%} of best fixed's mean, about the seeds' own spread"
"""why the margin is what it is, in the words each case's line gives"""


@dataclass(frozen=True)
class Equivalence:
    """A paired equivalence test that cannot pass vacuously: TOST within ± the margin counts only where the margin is
    below every limited baseline's effect on the same objective (E5), which a method as crippled would pass too."""

    margin: float
    """the half-width of the equivalence interval, in the objective's units"""
    p_tost: float
    """TOST's p (two one-sided t tests of the mean difference within ± the margin), unadjusted"""
    p_different: float
    """a two-sided t test of a mean difference of 0, unadjusted"""
    bound: float
    """the bound of the differences' 90% confidence interval farthest from 0: the smallest margin at which TOST, at
    0.05 unadjusted, would find them equivalent"""
    smallest: tuple[str, float] | None
    """the limited baseline of the smallest E5 effect, and that effect; None without E5 effects"""

    @property
    def blocked(self) -> str:
        """Why no equivalence can be shown at this margin, in words ('' where it can)."""
        if self.smallest is None:
            return "no E5 effects, so equivalence is not tested"
        name, effect = self.smallest
        return "" if effect > self.margin else (f"the objective cannot tell the counts apart here: {name}'s E5 effect "
                                                f"{effect:+.2f} is within the margin ± {self.margin:.2f}")

    @property
    def p_for(self) -> float:
        """p that the methods are equivalent: TOST's, or 1 where blocked."""
        return 1.0 if self.blocked else self.p_tost

    @property
    def e5(self) -> str:
        """The smallest E5 effect against the margin, for the case's line."""
        if self.smallest is None:
            return "no E5 study"
        name, effect = self.smallest
        return f"E5's smallest effect {name} {effect:+.2f}, {'above' if effect > self.margin else 'within'} the margin"


def equivalence(d, margin: float, effects: Mapping[str, float] | None) -> Equivalence:
    """The paired differences `d` tested for equivalence within ± `margin` and for a difference; `effects`: each
    limited baseline's mean effect on the objective (E5: its minus the reference counts',
    reports.figures.sensitivity's SensitivityRow.effect_sizes), None where the env has no E5 study. The equivalence
    stands only where `margin` is below the smallest effect."""
    sample = DescrStatsW(np.asarray(d, dtype=float))
    with np.errstate(divide="ignore", invalid="ignore"):  # differences without spread
        p_tost = sample.ttost_mean(-margin, margin)[0]
        p_different = sample.ttest_mean(0.0)[1]
        low, high = sample.tconfint_mean(alpha=2 * ALPHA)
    smallest = min(effects.items(), key=lambda item: item[1]) if effects else None
    return Equivalence(margin, float(p_tost), float(p_different), float(max(abs(low), abs(high))), smallest)


def best_xi_performs_as_well(e: Evidence) -> Claim:
    paper = "Optuna's best ξ performs as well as Optuna's best fixed counts (Fig. 4, Sec. V-B)."
    rule = (f"per env, on the seeds both ran: equivalent (✓) if TOST (statsmodels) puts the mean paired difference "
            f"within ± the margin ({MARGIN_REASON}) and that margin is below the "
            f"env's smallest limited-baseline effect on the same objective from E5 (`rig-autotune sensitivity`): a "
            f"wider one would pass a crippled baseline too, so there, and without an E5 study, equivalence is not "
            f"shown (?); different (✗) if a two-sided paired t test rejects equality; each p Holm-adjusted over the "
            f"envs, at {ALPHA:g}. 'Equivalent from ± x': the margin at which TOST would pass, the 90% CI's bound "
            f"farthest from 0. 'TPE best': the study's best trial, one seed, from which the confirmed mean regresses")
    units = "final image distance (mean eval distance over the last 3 epochs), mean ± std over seeds"
    cases, found, no_e5 = Cases(), [], []
    for env, methods in e.totals.items():
        xi, fixed = methods.get(BEST_XI), methods.get(BEST_FIXED)
        if xi and fixed:
            a, b = paired(by_seed(xi, xi.objective), by_seed(fixed, fixed.objective))
            if len(a) < 2:
                continue
            margin = MARGIN * fixed.objective.mean
            row = e.sensitivity.get(env)
            test = equivalence(a - b, margin, row.effect_sizes if row else None)
            if test.smallest is None:
                no_e5.append(f"`rig-autotune sensitivity --env {env} --profile {e.profile}`")
            gap = f"{env}: best ξ {'worse' if (a - b).mean() > 0 else 'better'} by {abs((a - b).mean()):.2f}"
            case = cases.add(test.p_for, test.p_different, f"{gap}, more than the seeds' noise",
                             f"{env}: {test.blocked}" if test.blocked else
                             f"{gap}, neither shown within ± {margin:.2f} nor shown different")
            found.append((case, env, xi, fixed, a - b, test))
    cases.decide()
    evidence = [f"{case.mark} {env}: best ξ {mean_std_runs(xi.objective, xi.runs, 2, _tpe_best(e, env, 'autotune'))}, "
                f"best fixed {mean_std_runs(fixed.objective, fixed.runs, 2, _tpe_best(e, env, 'fixed'))}; paired "
                f"difference {mean_difference(d)}, n={len(d)}, margin ± {test.margin:.2f} ({MARGIN_REASON}), "
                f"equivalent from ± {test.bound:.2f}; {test.e5}: "
                + (f"TOST p {p_text(test.p_tost)} (not counted), " if test.blocked else
                   f"TOST p {p_text(case.held_p)}, ")
                + f"t test p {p_text(case.refuted_p)}{bound_note(e.at_bound.get(env))}"
                for case, env, xi, fixed, d, test in found]
    missing = "; ".join(filter(None, [e.missing, f"no E5 effects to hold the margin against: {', '.join(no_e5)}"
                                      if no_e5 else ""]))
    return cases.claim("C3", paper, rule, units, evidence, missing, bounds_text(e.at_bound, [f[1] for f in found]))


def _tpe_best(e: Evidence, env: str, mode: str) -> str:
    """`; TPE best 7.82`: the TPE study's best trial beside its confirmed mean (the winner's curse)."""
    best = getattr(e.selected[env], mode) if env in e.selected else None
    return f"; TPE best {best.value:.2f}" if best else ""
