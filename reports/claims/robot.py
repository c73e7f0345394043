"""C2: -β-ELBO is larger with a larger workspace or a camera that shows more of the motion."""

from __future__ import annotations

import numpy as np
from scipy import stats

from reports.claims.cases import NO_DATA, Cases, Claim
from reports.claims.evidence import Evidence
from reports.common import MissingData
from reports.figures.elbo_robot import gather_elbo_robot

TRENDS = {"camera_elevation": (-1, "elevation towards top-down (−90°)"), "workspace_scale": (1, "workspace scale")}
"""per E1 robot variable: the sign of the expected trend over its conditions (sorted by value), and its name"""


def elbo_follows_the_view(e: Evidence) -> Claim:
    paper = "−β-ELBO is larger with a larger workspace or a camera that shows more of the motion (Fig. 3)."
    rule = ("per variable, Kendall's τ between the condition and each run's final L, one-sided: rising with the "
            "workspace, rising as the camera turns top-down. The −45° and ×1 conditions are the same runs (the "
            "default camera and workspace), in both trends, so the two are not independent")
    units = "final test −β-ELBO on reach goal images, mean ± std over seeds"
    try:
        data = gather_elbo_robot(e.catalog, e.profile)
    except MissingData as error:
        return Claim("C2", paper, rule, units, (), NO_DATA, str(error))
    cases, found = Cases(), []
    for variable, bands in data.conditions.items():
        sign, name = TRENDS[variable]
        # τ is rank-based: a condition's place in the value order is as good as its value
        order = np.concatenate([[i] * b.runs for i, b in enumerate(bands)])
        final = np.concatenate([[v[-1] for v in b.values] for b in bands])
        side, other = ("greater", "less") if sign > 0 else ("less", "greater")
        tau = stats.kendalltau(order, final, alternative=side)
        case = cases.add(float(tau.pvalue), float(stats.kendalltau(order, final, alternative=other).pvalue),
                         f"{name}: the final L runs the other way (τ = {tau.statistic:+.2f})",
                         f"{name}: no trend shown (τ = {tau.statistic:+.2f})")
        found.append((case, name, tau.statistic, bands))
    cases.decide()
    evidence = [f"{case.mark} {name}: " + ", ".join(f"{b.key} {b.mean[-1]:,.0f} ± {b.std[-1]:,.0f} (n={b.runs})"
                                                  for b in bands) + f"; Kendall's τ {tau:+.2f}, {case.p}"
                for case, name, tau, bands in found]
    return cases.claim("C2", paper, rule, units, evidence, "; ".join(data.source.notes))
