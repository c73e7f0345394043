"""C6: in the curricula, auto-tuning raises its counts after each switch of env and learns faster than fixed
counts."""

from __future__ import annotations

import numpy as np

from harness.definition import GIVEN, count_scale
from reports.claims.cases import Cases, Claim, mean_difference, one_sided, paired
from reports.claims.evidence import Evidence, bound_note, bounds_text, not_done
from reports.common import MissingData
from reports.figures.curriculum import gather_curriculum
from rig.envs import CURRICULA


def counts_rise_after_each_switch(e: Evidence) -> Claim:
    paper = ("In the curricula, auto-tuning raises its counts after each switch of env and learns faster than "
             "fixed counts (Fig. 6).")
    rule = ("per switch at epoch e: each auto-tuning run's N_e at e + 1 (the first count set from the new env's L) "
            "minus at e, a one-sided t test of > 0 (rose, ✓; did not, ✗, unchanged without spread too); and each "
            "run's mean image distance over the new stage, auto-tuning's minus fixed counts' on the seeds both "
            "ran, a one-sided paired t test of < 0 (faster, ✓) and of > 0 (slower, ✗); Holm over the cases")
    units = (f"N_e in the profile's env steps per epoch (the paper's × {count_scale(e.profile):.3g}); eval image "
             f"distance; means over runs")
    xi, fixed = GIVEN["autotune"], GIVEN["fixed"]
    cases, found, missing = Cases(), [], []
    for curriculum in CURRICULA:
        try:
            data = gather_curriculum(e.catalog, e.profile, curriculum)
        except MissingData as error:
            missing.append(str(error))
            continue
        if xi not in data.n_e or fixed not in data.n_e:
            missing.append(f"{curriculum}: both methods' runs are needed")
            continue
        n_e = data.n_e[xi]
        ends = [epoch for epoch, _ in data.switches] + [len(n_e.mean)]
        for (start, name), end in zip(data.switches, ends[1:]):
            if start + 1 >= len(n_e.mean):
                continue
            change = np.array([v[start + 1] - v[start] for v in n_e.values])
            ours, theirs = ({s: float(np.mean(v[start:end])) for s, v in zip(data.distance[m].seeds,
                                                                             data.distance[m].values)}
                            for m in (xi, fixed))
            gap = np.subtract(*paired(ours, theirs))
            where = f"{curriculum} → {name}"
            rose = cases.add(*one_sided(change, 1), f"{where}: N_e did not rise ({mean_difference(change)})",
                             f"{where}: N_e's change {mean_difference(change)} is within the noise")
            faster = cases.add(*one_sided(gap, -1), f"{where}: auto-tuning's distance over the stage is higher by "
                                                    f"{gap.mean():.2f}",
                               f"{where}: auto-tuning's distance over the stage differs by {mean_difference(gap)}, "
                               f"within the noise")
            found.append((where, start, rose, faster, n_e, data.n_e[fixed], change, gap, ours, theirs, curriculum))
    cases.decide()
    evidence = [f"{where} (epoch {start}, n={ne.runs}/{other.runs}): {rose.mark} N_e "
                f"{np.mean([v[start] for v in ne.values]):,.0f} → {np.mean([v[start + 1] for v in ne.values]):,.0f}, "
                f"change {mean_difference(change)}, {rose.p}; {faster.mark} image distance over the stage "
                f"{np.mean(list(ours.values())):.2f} (auto-tuning) vs {np.mean(list(theirs.values())):.2f} (fixed), "
                f"paired difference {mean_difference(gap)}, {faster.p}{bound_note(e.at_bound.get(c))}"
                for where, start, rose, faster, ne, other, change, gap, ours, theirs, c in found]
    unfinished = not_done(e.catalog, e.profile, True)
    if unfinished:
        missing.append(f"{'; '.join(unfinished)}: `make reproduce PROFILE={e.profile}` completes them")
    return cases.claim("C6", paper, rule, units, evidence, "; ".join(missing),
                       bounds_text(e.at_bound, dict.fromkeys(f[-1] for f in found)))
