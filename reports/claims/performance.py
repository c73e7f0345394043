"""C3: Optuna's best ξ performs as well as Optuna's best fixed counts."""

from __future__ import annotations

import numpy as np
from scipy import stats
from statsmodels.stats.weightstats import DescrStatsW

from reports.claims.cases import ALPHA, Cases, Claim, mean_difference, mean_std_runs, p_text, paired
from reports.claims.evidence import BEST_FIXED, BEST_XI, Evidence, bound_note, bounds_text, by_seed

MARGIN = 0.10
"""the equivalence margin, a fraction of the best fixed counts' mean final image distance (the paper states none;
why a tenth: docs/method.md#how-the-claims-are-decided)"""


def paired_equivalence(d, margin: float) -> tuple[float, float]:
    """C3's test of paired differences `d`: p that their mean lies within ± `margin` (TOST, as statsmodels'
    ttost_paired), and p that it differs from 0 (a two-sided paired t test)."""
    d = np.asarray(d, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(DescrStatsW(d).ttost_mean(-margin, margin)[0]), float(stats.ttest_1samp(d, 0.0).pvalue)


def best_xi_performs_as_well(e: Evidence) -> Claim:
    paper = "Optuna's best ξ performs as well as Optuna's best fixed counts (Fig. 4, Sec. V-B)."
    rule = (f"per env, on the seeds both ran: equivalent (✓) if TOST (statsmodels' ttost_paired) puts the mean "
            f"paired difference within ± {MARGIN:.0%} of the best fixed counts' mean; different (✗) if a two-sided "
            f"paired t test rejects equality; each p Holm-adjusted over the envs, at {ALPHA:g}")
    units = "final image distance (mean eval distance over the last 3 epochs), mean ± std over seeds"
    cases, found = Cases(), []
    for env, methods in e.totals.items():
        xi, fixed = methods.get(BEST_XI), methods.get(BEST_FIXED)
        if xi and fixed:
            a, b = paired(by_seed(xi, xi.objective), by_seed(fixed, fixed.objective))
            if len(a) < 2:
                continue
            margin = MARGIN * fixed.objective.mean
            gap = f"{env}: best ξ {'worse' if (a - b).mean() > 0 else 'better'} by {abs((a - b).mean()):.2f}"
            case = cases.add(*paired_equivalence(a - b, margin), f"{gap}, more than the seeds' noise",
                             f"{gap}, neither shown within ± {margin:.2f} nor shown different")
            found.append((case, env, xi, fixed, a - b, margin))
    cases.decide()
    evidence = [f"{case.mark} {env}: best ξ {mean_std_runs(xi.objective, xi.runs, 2)}, best fixed "
                f"{mean_std_runs(fixed.objective, fixed.runs, 2)}; paired difference {mean_difference(d)}, n={len(d)}, "
                f"margin ± {margin:.2f}: TOST p {p_text(case.held_p)}, t test p {p_text(case.refuted_p)}"
                f"{bound_note(e.at_bound.get(env))}"
                for case, env, xi, fixed, d, margin in found]
    return cases.claim("C3", paper, rule, units, evidence, e.missing, bounds_text(e.at_bound, [f[1] for f in found]))
