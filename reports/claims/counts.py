"""C4: auto-tuning always uses fewer gradient updates, exploration steps and stored transitions than fixed counts."""

from __future__ import annotations

from harness.definition import count_scale
from reports.claims.cases import Case, Cases, Claim, one_sided, paired
from reports.claims.evidence import BEST_FIXED, BEST_XI, Evidence, bound_note, bounds_text, by_seed

TOTALS = (("env_steps", "env steps"), ("grad_updates", "gradient updates"),
          ("capacity", "N_b (buffer capacity, mean over epochs)"))
"""the TotalsRow fields compared, and their names"""


def autotuning_uses_fewer_counts(e: Evidence) -> Claim:
    paper = ("Auto-tuning always uses fewer gradient updates, exploration steps and stored transitions than fixed "
             "counts (Sec. V-B).")
    rule = ("per env and quantity, on the seeds both ran: best ξ's total minus best fixed's, a one-sided paired t test "
            "of < 0 (✓) and of > 0 (✗; equal totals without spread too), Holm over the cases; 'stored transitions' is "
            "N_b, the buffer's capacity (its occupancy follows from the env steps); where neither method's N_b ever "
            "dropped a transition it changed nothing stored, nor the memory: that case is flagged (–) and not counted")
    units = "paper units (the profile's counts / its count scale), totals per run, means over seeds"
    scale = count_scale(e.profile)
    cases, found = Cases(), []
    for env, methods in e.totals.items():
        xi, fixed = methods.get(BEST_XI), methods.get(BEST_FIXED)
        if xi and fixed:
            parts = []
            for key, name in TOTALS:
                ours, theirs = getattr(xi, key), getattr(fixed, key)
                a, b = paired(by_seed(xi, ours), by_seed(fixed, theirs))
                ratio = ours.mean / theirs.mean
                short = name.split(" (")[0]
                # a capacity that never dropped a transition changed nothing stored: no case of the claim
                never_binding = key == "capacity" and max(xi.binding.values + fixed.binding.values) == 0
                case = None if never_binding else cases.add(*one_sided(a - b, -1),
                                                            f"{env}: auto-tuning used {ratio:.2f}× the {short}",
                                                            f"{env}: {ratio:.2f}× the {short}, within the noise")
                parts.append((case, name, ours.mean / scale, theirs.mean / scale, ratio))
            found.append((env, xi, fixed, parts))
    cases.decide()
    evidence = [f"{env} (n={xi.runs}/{fixed.runs}): " + "; ".join(_part(*part) for part in parts)
                + bound_note(e.at_bound.get(env)) for env, xi, fixed, parts in found]
    return cases.claim("C4", paper, rule, units, evidence, e.missing, bounds_text(e.at_bound, [f[0] for f in found]))


def _part(case: Case | None, name: str, ours: float, theirs: float, ratio: float) -> str:
    if case is None:
        return (f"– {name} {ours:,.0f} vs {theirs:,.0f} ({ratio:.2f}×), not counted: neither method's N_b ever dropped "
                f"a transition")
    return f"{case.mark} {name} {ours:,.0f} vs {theirs:,.0f} ({ratio:.2f}×, {case.p})"
