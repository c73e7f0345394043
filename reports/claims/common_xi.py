"""C7 (beyond the paper): one ξ, picked once from E2's four TPE studies over ξ, performs as well as each env's own best
ξ, and in the curricula as well as the paper's ξ."""

from __future__ import annotations

import numpy as np

from harness.common_xi import RULE, common_xi, leave_one_out, stored_curves
from harness.definition import COMMON_XI, GIVEN
from harness.records import PAPER_ENVS, Stat
from reports.claims.cases import ALPHA, NO_DATA, Cases, Claim, mean_difference, mean_std_runs, p_text, paired
from reports.claims.evidence import BEST_XI, Evidence, not_done
from reports.claims.performance import MARGIN, MARGIN_REASON, equivalence
from reports.common import by_method
from rig.envs import CURRICULA

REFERENCES = {False: BEST_XI, True: GIVEN["autotune"]}
"""what the common ξ is compared with: in E2's envs (curricula False) each env's best ξ, in the curricula the paper's"""


def one_xi_for_every_env(e: Evidence) -> Claim:
    paper = ("**Beyond the paper.** One ξ serves every env: picked once from E2's four TPE studies over ξ, it performs "
             "as well as each env's best ξ, and in the curricula as well as the paper's ξ.")
    rule = (f"the common ξ: {RULE}; leave one env out: the rule on the other three, and the left-out env's regret at "
            f"their ξ. Per env, on the seeds both ran, the common ξ's confirmation runs against the env's best ξ (the "
            f"curricula: the paper's given ξ) by C3's rule: equivalent (✓) if TOST puts the mean paired difference "
            f"within ± the margin ({MARGIN_REASON.replace('best fixed', 'the reference')}) and that margin is below "
            f"the env's smallest limited-baseline effect from E5 (without one, or above it, not shown: ?); different "
            f"(✗) if a two-sided paired t test rejects equality; each p Holm-adjusted over the envs, at {ALPHA:g}")
    units = ("regret: an env's smoothed final image distance at a ξ over its smoothed best, less 1; final image "
             "distance (mean eval distance over the last 3 epochs), mean ± std over seeds")
    try:
        curves = stored_curves(e.catalog, e.profile)
        xi = common_xi(curves)
    except ValueError as error:
        return Claim("C7", paper, rule, units, (), NO_DATA, f"{error}: `make reproduce PROFILE={e.profile}` runs them")
    evidence = [f"common ξ {xi:.3g}, each env's regret there: " +
                ", ".join(f"{c.env} {c.regret(xi):.1%}" for c in curves),
                "leave one env out, its regret at the other three's ξ: " +
                "; ".join(f"{t.env} {t.regret:.1%} (ξ {t.xi:.3g})" for t in leave_one_out(curves))]
    cases, found, absent = Cases(), [], []
    for curricula, reference in REFERENCES.items():
        confirmed = e.catalog.harness_studies(e.profile, "confirm", curricula)
        for env in (CURRICULA if curricula else PAPER_ENVS):
            runs = by_method(confirmed[env][0].complete) if env in confirmed else {}
            ours, theirs = runs.get(COMMON_XI, []), runs.get(reference, [])
            a, b = paired({r.seed: r.value for r in ours}, {r.seed: r.value for r in theirs})
            if len(a) < 2:
                absent.append(env)
                continue
            row = e.sensitivity.get(env)
            test = equivalence(a - b, MARGIN * float(np.mean([r.value for r in theirs])),
                               row.effect_sizes if row else None)
            gap = f"{env}: the common ξ {'worse' if (a - b).mean() > 0 else 'better'} by {abs((a - b).mean()):.2f}"
            case = cases.add(test.p_for, test.p_different, f"{gap}, more than the seeds' noise",
                             f"{env}: {test.blocked}" if test.blocked else
                             f"{gap}, neither shown within ± {test.margin:.2f} nor shown different")
            found.append((case, env, ours, theirs, curricula, a - b, test))
    cases.decide()
    for case, env, ours, theirs, curricula, d, test in found:
        ran = {r.params["xi"] for r in ours}
        other = f" (its confirmation ran ξ {', '.join(f'{x:.3g}' for x in sorted(ran))})" if ran != {xi} else ""
        name = "the paper's ξ" if curricula else "best ξ"
        ours_stat, theirs_stat = (Stat.of([r.value for r in runs]) for runs in (ours, theirs))
        evidence.append(f"{case.mark} {env}: common ξ{other} {mean_std_runs(ours_stat, len(ours), 2)}, {name} "
                        f"{theirs[0].params['xi']:.3g} {mean_std_runs(theirs_stat, len(theirs), 2)}; paired "
                        f"difference {mean_difference(d)}, n={len(d)}, margin ± {test.margin:.2f}, equivalent from "
                        f"± {test.bound:.2f}; {test.e5}: TOST p "
                        + (f"{p_text(test.p_tost)} (not counted)" if test.blocked else p_text(case.held_p))
                        + f", t test p {p_text(case.refuted_p)}")
    missing = [f"no common-xi confirmation runs beside the reference's in {', '.join(absent)}"] if absent else []
    missing += not_done(e.catalog, e.profile, False) + not_done(e.catalog, e.profile, True)
    return cases.claim("C7", paper, rule, units, evidence,
                       f"{'; '.join(missing)}: `make reproduce PROFILE={e.profile}` runs them (or `rig-autotune "
                       f"confirm --env ENV --common-xi-from DB...`)" if missing else "")
