"""C5: the limited baselines (too little exploration, buffer or updates) do worse."""

from __future__ import annotations

import numpy as np

from harness.definition import LIMITED_BASELINES
from reports.claims.cases import Cases, Claim, mean_difference, mean_std_runs, one_sided, paired
from reports.claims.evidence import BEST_FIXED, BEST_XI, Evidence, bound_note, bounds_text, by_seed


def limited_baselines_do_worse(e: Evidence) -> Claim:
    paper = "The limited baselines (too little exploration, buffer or updates) do worse (Fig. 4)."
    # a paired t test, not Wilcoxon's: why in docs/method.md#how-the-claims-are-decided
    rule = ("per env and baseline, on the seeds shared: worse than both best methods (✓) if a one-sided paired t "
            "test of its distance minus each best method's (> 0) rejects for both, p the larger of the two; better "
            "than either (✗) by the opposite test, p twice the smaller; Holm over the cases")
    units = "final image distance (mean eval distance over the last 3 epochs), mean ± std over seeds"
    cases, found = Cases(), []
    for env, methods in e.totals.items():
        best = {m: methods[m] for m in (BEST_XI, BEST_FIXED) if m in methods}
        for baseline in LIMITED_BASELINES:
            row = methods.get(baseline.name)
            if not row or not best:
                continue
            diffs = {m: np.subtract(*paired(by_seed(row, row.objective), by_seed(b, b.objective)))
                     for m, b in best.items()}
            tests = [one_sided(d, 1) for d in diffs.values()]
            name = f"{env}: {baseline.name}"
            case = cases.add(max(p for p, _ in tests), min(1.0, len(tests) * min(q for _, q in tests)),
                             f"{name} scores {row.objective.mean:.2f}, better than a best method",
                             f"{name} scores {row.objective.mean:.2f}, not shown worse than both best methods")
            found.append((case, env, baseline.name, row, diffs))
    cases.decide()
    short = {BEST_XI: "best ξ", BEST_FIXED: "best fixed"}
    evidence = [f"{case.mark} {env}, {name}: {mean_std_runs(row.objective, row.runs, 2)}; minus " +
                ", ".join(f"{short[m]} {mean_difference(d)}" for m, d in diffs.items()) + f"; {case.p}" +
                bound_note(e.at_bound.get(env))
                for case, env, name, row, diffs in found]
    return cases.claim("C5", paper, rule, units, evidence, e.missing,
                       bounds_text(e.at_bound, dict.fromkeys(f[1] for f in found)))
