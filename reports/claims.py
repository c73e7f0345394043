"""The paper's claims C1-C6, each checked against the study DBs by a rule stated with it.

`gather_claims` is a gatherer like those of reports.gather (catalog -> frozen dataclass, nothing
drawn): for each claim the numbers that bear on it and a verdict. A claim whose data is missing
gets the verdict "no data" and the command that makes the data. The rules are written here, once,
so that a reader can disagree with a verdict by reading one line.
"""

from __future__ import annotations

from dataclasses import dataclass
import numpy as np

from harness.definition import GIVEN, LIMITED_BASELINES, OPTUNA_BEST, count_scale
from harness.plan import Tally
from reports.gather import (PAPER_ENVS, ROBOT_PANELS, BandFigure, MissingData, Stat, TotalsRow, gather_curriculum,
                            gather_elbo_classes, gather_elbo_robot, gather_totals, harness_studies, stage_ends)
from reports.catalog import Catalog
from rig.envs import CURRICULA

REPRODUCED, PARTLY, NOT_REPRODUCED, NO_DATA = "reproduced", "partly", "not reproduced", "no data"


@dataclass(frozen=True)
class Claim:
    id: str
    """C1 ... C6"""
    paper: str
    """what the paper states"""
    rule: str
    """how the verdict is decided from the numbers"""
    evidence: tuple[str, ...]
    """our numbers, one line per env, setting or switch (mean ± std, n), each case marked ✓ (holds) or ✗"""
    verdict: str
    """reproduced, partly, not reproduced, or no data"""
    missing: str = ""
    """what data is missing and the command that makes it ('' when all is there)"""
    reason: str = ""
    """where the verdict is not 'reproduced': the cases that fail and by how much, in words"""


@dataclass(frozen=True)
class ClaimsTable:
    profile: str
    claims: tuple[Claim, ...]


class _Cases:
    """A claim's cases as its rule judges them: whether each holds and, for one that fails, why."""

    def __init__(self):
        self.held: list[bool] = []
        self.failures: list[str] = []

    def check(self, held: bool, failure: str) -> str:
        """Records a case; its mark, ✓ (holds) or ✗, for the evidence line."""
        self.held.append(bool(held))
        if not held:
            self.failures.append(failure)
        return "✓" if held else "✗"

    def claim(self, id_: str, paper: str, rule: str, evidence: list[str], missing: str = "") -> Claim:
        """Every case holds: reproduced; some: partly; none: not reproduced."""
        verdict = (NO_DATA if not self.held else REPRODUCED if all(self.held) else
                   PARTLY if any(self.held) else NOT_REPRODUCED)
        fail = "fails" if len(self.failures) == 1 else "fail"
        reason = f"{len(self.failures)} of {len(self.held)} cases {fail}: {'; '.join(self.failures)}" if self.failures else ""
        return Claim(id_, paper, rule, tuple(evidence), verdict, missing, reason)


def _s(stat: Stat, n: int, digits: int = 0) -> str:
    return f"{stat.mean:,.{digits}f} ± {stat.std:,.{digits}f} (n={n})"


def _c1(catalog: Catalog, profile: str) -> Claim:
    paper = "−β-ELBO rises as classes are added to the data and falls back as they are removed (Fig. 2)."
    rule = "per (β, z): L at the end of the {0..9} stage > at the end of the first {0, 1} stage, and > at the end of the last"
    try:
        figures = gather_elbo_classes(catalog, profile)
    except MissingData as error:
        return Claim("C1", paper, rule, (), NO_DATA, str(error))
    evidence, cases = [], _Cases()
    for data in figures:
        first, peak, last = stage_ends(data.panels[0].bands[0].mean)
        for band in data.panels[1].bands:
            start, top, end = (band.mean[i] for i in (first, peak, last))
            mark = cases.check(top > start and top > end, f"{band.key}: L with all ten classes ({top:,.0f}) is not above "
                                                          f"both ends ({start:,.0f}, {end:,.0f})")
            evidence.append(f"{mark} {data.source.studies[0][1]}, {band.key}: {start:,.0f} → {top:,.0f} → "
                            f"{end:,.0f} (std {band.std[peak]:,.0f} at the peak, n={band.runs})")
    return cases.claim("C1", paper, rule, evidence)


ROBOT_ORDER = {ROBOT_PANELS["camera_elevation"]: (-1, "elevation towards top-down (−90°)"),
               ROBOT_PANELS["workspace_scale"]: (1, "workspace scale")}
"""per E1 robot panel: the sign of the expected trend over its conditions (sorted by value), and its name"""


def _c2(catalog: Catalog, profile: str) -> Claim:
    paper = "−β-ELBO is larger with a larger workspace or a camera that shows more of the motion (Fig. 3)."
    rule = "final L strictly monotone over each variable's conditions: rising with the workspace, rising as the camera turns top-down"
    try:
        data = gather_elbo_robot(catalog, profile)
    except MissingData as error:
        return Claim("C2", paper, rule, (), NO_DATA, str(error))
    evidence, cases = [], _Cases()
    for panel in data.panels:
        sign, name = ROBOT_ORDER[panel.title]
        finals = [b.mean[-1] for b in panel.bands]
        mark = cases.check(np.all(sign * np.diff(finals) > 0), f"{name}: the final L is not monotone over the conditions")
        evidence.append(f"{mark} {name}: " + ", ".join(f"{b.key} {b.mean[-1]:,.0f} ± {b.std[-1]:,.0f} (n={b.runs})"
                                                for b in panel.bands))
    return cases.claim("C2", paper, rule, evidence, "; ".join(data.source.notes))


def _unfinished(catalog: Catalog, profile: str, curricula: bool) -> list[str]:
    """'<study>: k of n planned runs complete' for each confirmation study with some runs complete and some
    still to run (one with none is named where its data is missing; a run that failed with an error is not
    run again, so it is not waited for)."""
    notes = []
    for refs in harness_studies(catalog, profile, "confirm", curricula).values():
        ref = refs[0]
        tally = Tally.of(ref.storage.get_all_trials(ref.storage.get_study_id_from_name(ref.name), deepcopy=False))
        if 0 < tally.complete and tally.complete + tally.errors < ref.plan["budget"]:
            notes.append(f"`{ref.name}`: {tally.complete} of {ref.plan['budget']} planned runs complete")
    return notes


def _per_env(catalog: Catalog, profile: str) -> tuple[dict[str, dict[str, TotalsRow]], str]:
    """The confirmation totals by env and method, and a note on the paper's envs that have none and on the
    confirmation studies not yet finished."""
    try:
        rows = gather_totals(catalog, profile).rows
    except MissingData:
        rows = ()
    found: dict[str, dict[str, TotalsRow]] = {}
    for row in rows:
        found.setdefault(row.env, {})[row.method] = row
    absent = [env for env in PAPER_ENVS if env not in found]
    notes = ([f"no confirmation runs of {', '.join(absent)}"] if absent else []) + _unfinished(catalog, profile, False)
    missing = (f"{'; '.join(notes)}: `make reproduce PROFILE={profile}` (or per env `make study ENV=... "
               f"PROFILE={profile}` then `make confirm ENV=... PROFILE={profile}`)") if notes else ""
    return found, missing


BEST_XI, BEST_FIXED = OPTUNA_BEST["autotune"], OPTUNA_BEST["fixed"]


def _c3(found: dict, missing: str) -> Claim:
    paper = "Optuna's best ξ performs as well as Optuna's best fixed counts (Fig. 4, Sec. V-B)."
    rule = "per env: the two methods' mean final image distances differ by at most their pooled std over the seeds"
    evidence, cases = [], _Cases()
    for env, methods in found.items():
        xi, fixed = methods.get(BEST_XI), methods.get(BEST_FIXED)
        if xi and fixed:
            gap, pooled = xi.objective.mean - fixed.objective.mean, np.sqrt((xi.objective.std ** 2 + fixed.objective.std ** 2) / 2)
            mark = cases.check(abs(gap) <= pooled, f"{env}: best ξ is {'worse' if gap > 0 else 'better'} by {abs(gap):.2f}, "
                                                   f"more than the pooled std {pooled:.2f}")
            evidence.append(f"{mark} {env}: best ξ {_s(xi.objective, xi.runs, 2)}, best fixed {_s(fixed.objective, fixed.runs, 2)}; "
                            f"difference {gap:+.2f}, pooled std {pooled:.2f}")
    return cases.claim("C3", paper, rule, evidence, missing)


TOTALS = (("env_steps", "env steps"), ("grad_updates", "gradient updates"), ("mean_buffer", "stored transitions (mean over epochs)"))


def _c4(found: dict, missing: str, scale: float) -> Claim:
    paper = "Auto-tuning always uses fewer gradient updates, exploration steps and stored transitions than fixed counts (Sec. V-B)."
    rule = "per env and quantity: the best-ξ runs' mean total < the best-fixed runs' (ratio < 1)"
    evidence, cases = [], _Cases()
    for env, methods in found.items():
        xi, fixed = methods.get(BEST_XI), methods.get(BEST_FIXED)
        if xi and fixed:
            parts = []
            for key, name in TOTALS:
                ratio = getattr(xi, key).mean / getattr(fixed, key).mean
                mark = cases.check(ratio < 1, f"{env}: auto-tuning used {ratio:.2f}× the {name.split(' (')[0]}")
                parts.append(f"{mark} {name} {getattr(xi, key).mean / scale:,.0f} vs {getattr(fixed, key).mean / scale:,.0f} "
                             f"({ratio:.2f}×)")
            evidence.append(f"{env} (paper units, n={xi.runs}/{fixed.runs}): " + "; ".join(parts))
    return cases.claim("C4", paper, rule, evidence, missing)


def _c5(found: dict, missing: str) -> Claim:
    paper = "The limited baselines (too little exploration, buffer or updates) do worse (Fig. 4)."
    rule = "per env and baseline: its mean final image distance > both best methods' means"
    evidence, cases = [], _Cases()
    for env, methods in found.items():
        best = [methods[m].objective.mean for m in (BEST_XI, BEST_FIXED) if m in methods]
        if not best:
            continue
        for baseline in LIMITED_BASELINES:
            row = methods.get(baseline.name)
            if row:
                mark = cases.check(row.objective.mean > max(best), f"{env}: {baseline.name} scores {row.objective.mean:.2f}, "
                                                                   f"not worse than both best methods")
                evidence.append(f"{mark} {env}, {baseline.name}: {_s(row.objective, row.runs, 2)} against the best methods' "
                                f"{', '.join(f'{b:.2f}' for b in best)}")
    return cases.claim("C5", paper, rule, evidence, missing)


def _c6(catalog: Catalog, profile: str) -> Claim:
    paper = ("In the curricula, auto-tuning raises its counts after each switch of env and learns faster than "
             "fixed counts (Fig. 6).")
    rule = ("per switch at epoch e: auto-tuning's mean N_e at e + 1 (the first count set from the new env's L) > at e; "
            "and its mean image distance over the new stage is below the fixed counts' by more than the difference's "
            "standard error (each method's std over its runs, averaged over the stage's epochs, / sqrt(runs))")
    evidence, cases, missing = [], _Cases(), []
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
            before, after = n_e[xi].mean[start], n_e[xi].mean[start + 1]
            ours, theirs = (float(np.mean(distance[m].mean[start:end])) for m in (xi, fixed))
            # A gap within the seeds' noise is no evidence of faster learning.
            error = float(np.sqrt(sum(np.mean(distance[m].std[start:end]) ** 2 / distance[m].runs for m in (xi, fixed))))
            rose = cases.check(after > before, f"{curriculum} → {name}: N_e did not rise ({before:,.0f} → {after:,.0f})")
            gap = theirs - ours
            slower = (f"{curriculum} → {name}: auto-tuning's distance over the stage is lower by only {gap:.2f}, within "
                      f"the standard error {error:.2f}" if gap > 0 else
                      f"{curriculum} → {name}: auto-tuning's distance over the stage is higher by {-gap:.2f}")
            faster = cases.check(gap > error, slower)
            evidence.append(f"{curriculum} → {name} (epoch {start}): {rose} N_e {before:,.0f} → {after:,.0f}; "
                            f"{faster} image distance over the stage {ours:.2f} (auto-tuning) vs {theirs:.2f} "
                            f"(fixed), standard error {error:.2f}, n={n_e[xi].runs}/{n_e[fixed].runs}")
    unfinished = _unfinished(catalog, profile, True)
    if unfinished:
        missing.append(f"{'; '.join(unfinished)}: `make reproduce PROFILE={profile}` completes them")
    return cases.claim("C6", paper, rule, evidence, "; ".join(missing))


def gather_claims(catalog: Catalog, profile: str) -> ClaimsTable:
    """C1-C6 with their numbers and verdicts, from whatever the DBs hold."""
    found, missing = _per_env(catalog, profile)
    return ClaimsTable(profile, (_c1(catalog, profile), _c2(catalog, profile), _c3(found, missing),
                                 _c4(found, missing, count_scale(profile)), _c5(found, missing), _c6(catalog, profile)))
