"""The paper's claims C1-C6, each checked against the study DBs by a rule stated with it.

`gather_claims` reads the numbers that bear on each claim through the gatherers of reports.gather (catalog
-> frozen dataclass, nothing decided), then decides each case of a claim by a test that tells an effect
from the seeds' noise, and the claim from its cases. A claim whose data is missing gets the verdict
"no data" and the command that makes the data. The rules are written here, once, and each in its row of
REPORT.md, so that a reader can disagree with a verdict by reading one line.

Every case asks two one-sided questions: does the claim hold (✓), is it refuted (✗); neither at the
level ALPHA, after Holm's correction over the claim's cases, leaves it inconclusive (?). The tests are
scipy's and statsmodels': the confirmation runs of every method share seeds (1000-1009), and their
results correlate by seed (r = 0.4-0.8 at quick), so methods are compared by paired t tests on the
seeds both ran, equivalence by TOST, a trend by Kendall's tau. rliable (Agarwal et al., NeurIPS 2021)
was weighed and left out: its stratified bootstrap, IQM and probability of improvement aggregate many
tasks' runs into one score without pairing them, while each case here compares two methods on one env
over shared seeds, the correlation a paired test uses.
"""

from __future__ import annotations

import gc
from dataclasses import dataclass

import numpy as np
from optuna.trial import TrialState
from scipy import stats
from statsmodels.stats.multitest import multipletests
from statsmodels.stats.weightstats import ttost_paired

from harness.definition import GIVEN, LIMITED_BASELINES, OPTUNA_BEST, count_scale
from harness.records import PAPER_ENVS, Catalog, Stat
from reports.gather import (AT_BOUND, ROBOT_PANELS, BandFigure, MissingData, TotalsRow, gather_curriculum,
                            gather_elbo_classes, gather_elbo_robot, gather_regime, gather_totals, stage_ends)
from rig.envs import CURRICULA

REPRODUCED, PARTLY, NOT_REPRODUCED, INCONCLUSIVE, NO_DATA = ("reproduced", "partly", "not reproduced", "inconclusive",
                                                             "no data")
HELD, FAILED, OPEN = "✓", "✗", "?"
"""a case's marks: the claim holds, is refuted, neither is shown"""
ALPHA = 0.05
"""the level of every test, its p Holm-adjusted over the claim's cases"""
MARGIN = 0.10
"""C3's equivalence margin, a fraction of the best fixed counts' mean final image distance. The paper states
none. A relative margin serves envs whose distances differ; a tenth is about the seeds' own spread (a method's
std over seeds is 2-21% of its mean at quick) and within what 10 paired seeds resolve (the standard error of
their mean difference is 2-5% of the mean), so the test can come out either way."""


@dataclass(frozen=True)
class Claim:
    id: str
    """C1 ... C6"""
    paper: str
    """what the paper states"""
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


@dataclass(frozen=True)
class ClaimsTable:
    profile: str
    claims: tuple[Claim, ...]
    at_bound: tuple[tuple[str, float], ...] = ()
    """per env, the share of its auto-tuned confirmation epochs with N_e at a bound (what `bounds` is decided on)"""


@dataclass
class _Case:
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
        return f"p {_p(self.refuted_p if self.mark == FAILED else self.held_p)}"


class _Cases:
    """A claim's cases: added with their p-values, decided together (Holm over the cases), then the claim."""

    def __init__(self):
        self.cases: list[_Case] = []

    def add(self, p_for: float, p_against: float, refuted: str, open_: str) -> _Case:
        case = _Case(float(np.nan_to_num(p_for, nan=1.0)), float(np.nan_to_num(p_against, nan=1.0)), refuted, open_)
        self.cases.append(case)
        return case

    def decide(self) -> None:
        if not self.cases:
            return
        held, held_p = _holm([c.p_for for c in self.cases])
        refuted, refuted_p = _holm([c.p_against for c in self.cases])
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


def _holm(pvalues: list[float]) -> tuple[list[bool], list[float]]:
    # statsmodels' Holm ends with gc.collect() (for its large arrays), a full collection of this process's heap:
    # 137 ms a call where torch, Optuna and matplotlib are loaded. Frozen objects are left out of it (0.05 ms).
    gc.freeze()
    try:
        reject, adjusted, _, _ = multipletests(pvalues, alpha=ALPHA, method="holm")
    finally:
        gc.unfreeze()
    return list(reject), list(adjusted)


def _p(p: float) -> str:
    return "< 0.001" if p < 0.001 else f"{p:.3f}" if p < 0.1 else f"{p:.2f}"


def _one_sided(d, sign: int) -> tuple[float, float]:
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


def _paired(a: dict, b: dict) -> tuple[np.ndarray, np.ndarray]:
    """The values of the seeds both `a` and `b` (seed -> value) have, in seed order."""
    seeds = sorted(set(a) & set(b))
    return np.array([a[s] for s in seeds], dtype=float), np.array([b[s] for s in seeds], dtype=float)


def _diff(d) -> str:
    """A mean difference and its standard error."""
    d = np.asarray(d, dtype=float)
    return f"{d.mean():+,.2f} (SE {stats.sem(d) if len(d) > 1 else float('nan'):,.2f})"


def _by_seed(row: TotalsRow, stat: Stat) -> dict:
    return dict(zip(row.seeds, stat.values))


def _s(stat: Stat, n: int, digits: int = 0) -> str:
    return f"{stat.mean:,.{digits}f} ± {stat.std:,.{digits}f} (n={n})"


def _c1(catalog: Catalog, profile: str) -> Claim:
    paper = "−β-ELBO rises as classes are added to the data and falls back as they are removed (Fig. 2)."
    rule = ("per (β, z), each run's L at the end of the {0..9} stage minus at the end of the first {0, 1} stage "
            "(rises) and minus at the end of the last (falls back): a one-sided t test of each, > 0")
    units = "−β-ELBO on the stage's held-out images, mean over the runs"
    try:
        figures = gather_elbo_classes(catalog, profile)
    except MissingData as error:
        return Claim("C1", paper, rule, units, (), NO_DATA, str(error))
    cases, found = _Cases(), []
    for data in figures:
        ends = stage_ends(data.panels[0].bands[0].mean)
        for band in data.panels[1].bands:
            start, top, end = (np.array([v[i] for v in band.values]) for i in ends)
            name = f"{data.source.studies[0][1]}, {band.key}"
            rise = cases.add(*_one_sided(top - start, 1), f"{name}: L does not rise to the ten classes "
                                                          f"({start.mean():,.0f} → {top.mean():,.0f})",
                             f"{name}: the rise {_diff(top - start)} is within the noise")
            fall = cases.add(*_one_sided(top - end, 1), f"{name}: L does not fall back ({top.mean():,.0f} → "
                                                        f"{end.mean():,.0f})",
                             f"{name}: the fall {_diff(top - end)} is within the noise")
            found.append((rise, fall, name, start, top, end, band))
    cases.decide()
    evidence = [f"{name}: {start.mean():,.0f} → {top.mean():,.0f} → {end.mean():,.0f} (std {band.std[ends[1]]:,.0f} "
                f"at the peak, n={band.runs}); {rise.mark} rises, {rise.p}; {fall.mark} falls back, {fall.p}"
                for rise, fall, name, start, top, end, band in found]
    return cases.claim("C1", paper, rule, units, evidence)


ROBOT_ORDER = {ROBOT_PANELS["camera_elevation"]: (-1, "elevation towards top-down (−90°)"),
               ROBOT_PANELS["workspace_scale"]: (1, "workspace scale")}
"""per E1 robot panel: the sign of the expected trend over its conditions (sorted by value), and its name"""


def _c2(catalog: Catalog, profile: str) -> Claim:
    paper = "−β-ELBO is larger with a larger workspace or a camera that shows more of the motion (Fig. 3)."
    rule = ("per variable, Kendall's τ between the condition and each run's final L, one-sided: rising with the "
            "workspace, rising as the camera turns top-down. The −45° and ×1 conditions are the same runs (the "
            "default camera and workspace), in both trends, so the two are not independent")
    units = "final test −β-ELBO on reach goal images, mean ± std over seeds"
    try:
        data = gather_elbo_robot(catalog, profile)
    except MissingData as error:
        return Claim("C2", paper, rule, units, (), NO_DATA, str(error))
    cases, found = _Cases(), []
    for panel in data.panels:
        sign, name = ROBOT_ORDER[panel.title]
        # τ is rank-based: a condition's place in the value order is as good as its value
        order = np.concatenate([[i] * b.runs for i, b in enumerate(panel.bands)])
        final = np.concatenate([[v[-1] for v in b.values] for b in panel.bands])
        side, other = ("greater", "less") if sign > 0 else ("less", "greater")
        tau = stats.kendalltau(order, final, alternative=side)
        case = cases.add(float(tau.pvalue), float(stats.kendalltau(order, final, alternative=other).pvalue),
                         f"{name}: the final L runs the other way (τ = {tau.statistic:+.2f})",
                         f"{name}: no trend shown (τ = {tau.statistic:+.2f})")
        found.append((case, name, tau.statistic, panel))
    cases.decide()
    evidence = [f"{case.mark} {name}: " + ", ".join(f"{b.key} {b.mean[-1]:,.0f} ± {b.std[-1]:,.0f} (n={b.runs})"
                                                  for b in panel.bands) + f"; Kendall's τ {tau:+.2f}, {case.p}"
                for case, name, tau, panel in found]
    return cases.claim("C2", paper, rule, units, evidence, "; ".join(data.source.notes))


def _not_done(catalog: Catalog, profile: str, curricula: bool) -> list[str]:
    """For each confirmation study with some runs complete: its planned runs not complete (still to run, or
    failed without a COMPLETE retry: one that failed with an error is not run again). One with none
    complete is named where its data is missing."""
    notes = []
    for refs in catalog.harness_studies(profile, "confirm", curricula).values():
        ref = refs[0]
        complete = len(ref.complete)
        if not complete or complete >= ref.plan.budget:
            continue
        taken = {(r.method, r.seed) for r in ref.runs if r.state != TrialState.FAIL}  # done, or a retry to come
        lost = sorted({(r.method, r.seed, r.error) for r in ref.runs
                       if r.state == TrialState.FAIL and (r.method, r.seed) not in taken})
        failed = "; ".join(f"{method} seed {seed} failed{' with an error (not rerun)' if error else ''}"
                           for method, seed, error in lost)
        notes.append(f"`{ref.name}`: {complete} of {ref.plan.budget} planned runs complete"
                     + (f", without a COMPLETE retry: {failed}" if failed else ""))
    return notes


def _per_env(catalog: Catalog, profile: str) -> tuple[dict[str, dict[str, TotalsRow]], str]:
    """The confirmation totals by env and method, and a note on the paper's envs that have none and on the
    confirmation studies not yet complete."""
    try:
        rows = gather_totals(catalog, profile).rows
    except MissingData:
        rows = ()
    found: dict[str, dict[str, TotalsRow]] = {}
    for row in rows:
        found.setdefault(row.env, {})[row.method] = row
    absent = [env for env in PAPER_ENVS if env not in found]
    notes = ([f"no confirmation runs of {', '.join(absent)}"] if absent else []) + _not_done(catalog, profile, False)
    missing = (f"{'; '.join(notes)}: `make reproduce PROFILE={profile}` (or per env `make study ENV=... "
               f"PROFILE={profile}` then `make confirm ENV=... PROFILE={profile}`)") if notes else ""
    return found, missing


BEST_XI, BEST_FIXED = OPTUNA_BEST["autotune"], OPTUNA_BEST["fixed"]


def _at_bound(catalog: Catalog, profile: str) -> dict[str, float]:
    """The share of epochs at a bound of each env's (and curriculum's) confirmation runs of ξ."""
    try:
        rows = gather_regime(catalog, profile).rows
    except MissingData:
        return {}
    return {r.env: r.bounds.share for r in rows if r.method in (BEST_XI, GIVEN["autotune"])}


def _bound_note(share: float | None) -> str:
    return f" (auto-tuning's N_e at a bound in {share:.0%} of its epochs)" if share is not None and share > AT_BOUND else ""


def _bounds(shares: dict[str, float], envs) -> str:
    """The claim's envs whose auto-tuned runs sat at a bound in most epochs, in words ('' if none)."""
    at = {env: shares[env] for env in envs if shares.get(env, 0) > AT_BOUND}
    return (f"On {', '.join(at)} auto-tuning's N_e sat at a bound in {', '.join(f'{s:.0%}' for s in at.values())} of "
            f"its epochs (more than {AT_BOUND:.0%}): there the verdict compares the bounds, not the method") if at else ""


def _c3(found: dict, missing: str, shares: dict[str, float]) -> Claim:
    paper = "Optuna's best ξ performs as well as Optuna's best fixed counts (Fig. 4, Sec. V-B)."
    rule = (f"per env, on the seeds both ran: equivalent (✓) if TOST (statsmodels' ttost_paired) puts the mean "
            f"paired difference within ± {MARGIN:.0%} of the best fixed counts' mean; different (✗) if a two-sided "
            f"paired t test rejects equality; each p Holm-adjusted over the envs, at {ALPHA:g}")
    units = "final image distance (mean eval distance over the last 3 epochs), mean ± std over seeds"
    cases, found_ = _Cases(), []
    for env, methods in found.items():
        xi, fixed = methods.get(BEST_XI), methods.get(BEST_FIXED)
        if xi and fixed:
            a, b = _paired(_by_seed(xi, xi.objective), _by_seed(fixed, fixed.objective))
            if len(a) < 2:
                continue
            margin = MARGIN * fixed.objective.mean
            with np.errstate(divide="ignore", invalid="ignore"):
                p_equivalent = ttost_paired(a, b, -margin, margin)[0]
            gap = f"{env}: best ξ {'worse' if (a - b).mean() > 0 else 'better'} by {abs((a - b).mean()):.2f}"
            case = cases.add(p_equivalent, stats.ttest_rel(a, b).pvalue, f"{gap}, more than the seeds' noise",
                             f"{gap}, neither shown within ± {margin:.2f} nor shown different")
            found_.append((case, env, xi, fixed, a - b, margin))
    cases.decide()
    evidence = [f"{case.mark} {env}: best ξ {_s(xi.objective, xi.runs, 2)}, best fixed "
                f"{_s(fixed.objective, fixed.runs, 2)}; paired difference {_diff(d)}, n={len(d)}, margin ± {margin:.2f}: TOST p {_p(case.held_p)}, "
                f"t test p {_p(case.refuted_p)}{_bound_note(shares.get(env))}"
                for case, env, xi, fixed, d, margin in found_]
    return cases.claim("C3", paper, rule, units, evidence, missing, _bounds(shares, [f[1] for f in found_]))


TOTALS = (("env_steps", "env steps"), ("grad_updates", "gradient updates"),
          ("capacity", "N_b (buffer capacity, mean over epochs)"))


def _c4(found: dict, missing: str, scale: float, shares: dict[str, float]) -> Claim:
    paper = ("Auto-tuning always uses fewer gradient updates, exploration steps and stored transitions than fixed "
             "counts (Sec. V-B).")
    rule = ("per env and quantity, on the seeds both ran: best ξ's total minus best fixed's, a one-sided paired t test "
            "of < 0 (✓) and of > 0 (✗; equal totals without spread too), Holm over the cases; 'stored transitions' is "
            "N_b, the buffer's capacity (its occupancy follows from the env steps), flagged where neither method's "
            "N_b ever dropped a transition: there it changed nothing stored, nor the memory")
    units = "paper units (the profile's counts / its count scale), totals per run, means over seeds"
    cases, found_ = _Cases(), []
    for env, methods in found.items():
        xi, fixed = methods.get(BEST_XI), methods.get(BEST_FIXED)
        if xi and fixed:
            parts = []
            for key, name in TOTALS:
                ours, theirs = getattr(xi, key), getattr(fixed, key)
                a, b = _paired(_by_seed(xi, ours), _by_seed(fixed, theirs))
                ratio = ours.mean / theirs.mean
                short = name.split(" (")[0]
                never_binding = key == "capacity" and max(xi.binding.values + fixed.binding.values) == 0
                parts.append((cases.add(*_one_sided(a - b, -1), f"{env}: auto-tuning used {ratio:.2f}× the {short}",
                                        f"{env}: {ratio:.2f}× the {short}, within the noise"),
                              name, ours.mean / scale, theirs.mean / scale, ratio,
                              ", though neither method's N_b ever dropped a transition" if never_binding else ""))
            found_.append((env, xi, fixed, parts))
    cases.decide()
    evidence = [f"{env} (n={xi.runs}/{fixed.runs}): " + "; ".join(f"{case.mark} {name} {ours:,.0f} vs {theirs:,.0f} "
                                                             f"({ratio:.2f}×, {case.p}){note}"
                                                             for case, name, ours, theirs, ratio, note in parts)
                + _bound_note(shares.get(env)) for env, xi, fixed, parts in found_]
    return cases.claim("C4", paper, rule, units, evidence, missing, _bounds(shares, [f[0] for f in found_]))


def _c5(found: dict, missing: str, shares: dict[str, float]) -> Claim:
    paper = "The limited baselines (too little exploration, buffer or updates) do worse (Fig. 4)."
    # A paired t test rather than Wilcoxon's signed-rank test: one test throughout (C3's TOST is a t test), and
    # Wilcoxon's exact p cannot go below 1/1024 with 10 seeds. On the runs of results/quick both gave the same marks.
    rule = ("per env and baseline, on the seeds shared: worse than both best methods (✓) if a one-sided paired t "
            "test of its distance minus each best method's (> 0) rejects for both, p the larger of the two; better "
            "than either (✗) by the opposite test, p twice the smaller; Holm over the cases")
    units = "final image distance (mean eval distance over the last 3 epochs), mean ± std over seeds"
    cases, found_ = _Cases(), []
    for env, methods in found.items():
        best = {m: methods[m] for m in (BEST_XI, BEST_FIXED) if m in methods}
        for baseline in LIMITED_BASELINES:
            row = methods.get(baseline.name)
            if not row or not best:
                continue
            diffs = {m: np.subtract(*_paired(_by_seed(row, row.objective), _by_seed(b, b.objective)))
                     for m, b in best.items()}
            tests = [_one_sided(d, 1) for d in diffs.values()]
            name = f"{env}: {baseline.name}"
            case = cases.add(max(p for p, _ in tests), min(1.0, len(tests) * min(q for _, q in tests)),
                             f"{name} scores {row.objective.mean:.2f}, better than a best method",
                             f"{name} scores {row.objective.mean:.2f}, not shown worse than both best methods")
            found_.append((case, env, baseline.name, row, diffs))
    cases.decide()
    short = {BEST_XI: "best ξ", BEST_FIXED: "best fixed"}
    evidence = [f"{case.mark} {env}, {name}: {_s(row.objective, row.runs, 2)}; minus " +
                ", ".join(f"{short[m]} {_diff(d)}" for m, d in diffs.items()) + f"; {case.p}" + _bound_note(shares.get(env))
                for case, env, name, row, diffs in found_]
    return cases.claim("C5", paper, rule, units, evidence, missing, _bounds(shares, dict.fromkeys(f[1] for f in found_)))


def _c6(catalog: Catalog, profile: str, shares: dict[str, float]) -> Claim:
    paper = ("In the curricula, auto-tuning raises its counts after each switch of env and learns faster than "
             "fixed counts (Fig. 6).")
    rule = ("per switch at epoch e: each auto-tuning run's N_e at e + 1 (the first count set from the new env's L) "
            "minus at e, a one-sided t test of > 0 (rose, ✓; did not, ✗, unchanged without spread too); and each "
            "run's mean image distance over the new stage, auto-tuning's minus fixed counts' on the seeds both "
            "ran, a one-sided paired t test of < 0 (faster, ✓) and of > 0 (slower, ✗); Holm over the cases")
    units = (f"N_e in the profile's env steps per epoch (the paper's × {count_scale(profile):.3g}); eval image "
             f"distance; means over runs")
    cases, found, missing = _Cases(), [], []
    for curriculum in CURRICULA:
        try:
            data: BandFigure = gather_curriculum(catalog, profile, curriculum)
        except MissingData as error:
            missing.append(str(error))
            continue
        n_e, distance = ({b.key: b for b in data.panels[i].bands} for i in (0, 2))
        xi, fixed = GIVEN["autotune"], GIVEN["fixed"]
        if xi not in n_e or fixed not in n_e:
            missing.append(f"{curriculum}: both methods' runs are needed")
            continue
        bounds = [e for e, _ in data.switches] + [len(n_e[xi].mean)]
        for (start, name), end in zip(data.switches, bounds[1:]):
            if start + 1 >= len(n_e[xi].mean):
                continue
            change = np.array([v[start + 1] - v[start] for v in n_e[xi].values])
            ours, theirs = ({s: float(np.mean(v[start:end])) for s, v in zip(distance[m].seeds, distance[m].values)}
                            for m in (xi, fixed))
            gap = np.subtract(*_paired(ours, theirs))
            where = f"{curriculum} → {name}"
            rose = cases.add(*_one_sided(change, 1), f"{where}: N_e did not rise ({_diff(change)})",
                             f"{where}: N_e's change {_diff(change)} is within the noise")
            faster = cases.add(*_one_sided(gap, -1), f"{where}: auto-tuning's distance over the stage is higher by "
                                                     f"{gap.mean():.2f}",
                               f"{where}: auto-tuning's distance over the stage differs by {_diff(gap)}, within the noise")
            found.append((where, start, rose, faster, n_e[xi], n_e[fixed], change, gap, ours, theirs, curriculum))
    cases.decide()
    evidence = [f"{where} (epoch {start}, n={ne.runs}/{other.runs}): {rose.mark} N_e "
                f"{np.mean([v[start] for v in ne.values]):,.0f} → {np.mean([v[start + 1] for v in ne.values]):,.0f}, "
                f"change {_diff(change)}, {rose.p}; {faster.mark} image distance over the stage "
                f"{np.mean(list(ours.values())):.2f} (auto-tuning) vs {np.mean(list(theirs.values())):.2f} (fixed), "
                f"paired difference {_diff(gap)}, {faster.p}{_bound_note(shares.get(c))}"
                for where, start, rose, faster, ne, other, change, gap, ours, theirs, c in found]
    unfinished = _not_done(catalog, profile, True)
    if unfinished:
        missing.append(f"{'; '.join(unfinished)}: `make reproduce PROFILE={profile}` completes them")
    return cases.claim("C6", paper, rule, units, evidence, "; ".join(missing),
                       _bounds(shares, dict.fromkeys(f[-1] for f in found)))


def gather_claims(catalog: Catalog, profile: str) -> ClaimsTable:
    """C1-C6 with their numbers and verdicts, from whatever the DBs hold."""
    found, missing = _per_env(catalog, profile)
    shares = _at_bound(catalog, profile)
    return ClaimsTable(profile, (_c1(catalog, profile), _c2(catalog, profile), _c3(found, missing, shares),
                                 _c4(found, missing, count_scale(profile), shares), _c5(found, missing, shares),
                                 _c6(catalog, profile, shares)), tuple(shares.items()))


RUN_FIELDS = frozenset({"env", "mode", "seed", "vae_seed", "xi", "n_e", "n_b", "n_theta", "threads", "device"})
"""the config fields a run sets for itself (its env, method, seed and counts, where it ran), not its profile's"""


@dataclass(frozen=True)
class ClaimsChange:
    """The claims of an earlier run of the reproduction at this profile's name (say, before its profile changed)
    beside this one's, decided by the same rules."""

    profile: str
    changed: tuple[tuple[str, str, str], ...]
    """the profile's config fields whose values differ: (field, before, now); a field only one of them recorded
    (added to the code between them) is left out"""
    shares: tuple[tuple[str, float | None, float | None], ...]
    """per env: the share of auto-tuning's epochs with N_e at a bound, before and now (None: no such runs)"""
    rows: tuple[tuple[Claim, Claim], ...]
    """each claim, before and now"""


def _configs(catalog: Catalog, profile: str) -> dict[str, dict]:
    """A config per env: the first COMPLETE run's of its confirmation study, else of a TPE study."""
    found: dict[str, dict] = {}
    for kind in ("confirm", "tpe"):
        for curricula in (False, True):
            for env, refs in catalog.harness_studies(profile, kind, curricula).items():
                run = None if env in found else \
                    next((run for ref in refs for run in ref.complete if run.config is not None), None)
                if run is not None:
                    found[env] = run.config
    return found


def _shown(value) -> str:
    return f"{value:,}" if isinstance(value, int) and not isinstance(value, bool) else \
        str(tuple(value)) if isinstance(value, list) else str(value)


def gather_claims_change(before: Catalog, catalog: Catalog, profile: str, now: ClaimsTable) -> ClaimsChange:
    """`now` (gather_claims of `catalog`) beside the claims of `before`, the profile's fields that changed
    between the two (compared env by env) and the share of auto-tuned epochs at a bound in each."""
    old, new = _configs(before, profile), _configs(catalog, profile)
    changed = {}
    for env in (env for env in new if env in old):
        for name in sorted((set(old[env]) & set(new[env])) - RUN_FIELDS):
            if old[env][name] != new[env][name]:
                changed.setdefault(name, (_shown(old[env][name]), _shown(new[env][name])))
    then = gather_claims(before, profile)
    shares_before, shares_now = dict(then.at_bound), dict(now.at_bound)
    return ClaimsChange(profile, tuple((name, *values) for name, values in changed.items()),
                        tuple((env, shares_before.get(env), shares_now.get(env))
                              for env in dict.fromkeys([*shares_before, *shares_now])),
                        tuple(zip(then.claims, now.claims)))
