"""What every claim is decided from: the DBs, the confirmation totals by env and method, what is still missing, how
often auto-tuning sat at its bounds, what the objective detects (E5) and the TPE studies' best trials. A claim is a
function of an Evidence (reports.claims.CLAIMS)."""

from __future__ import annotations

from dataclasses import dataclass

from optuna.trial import TrialState

from harness.definition import GIVEN, OPTUNA_BEST
from harness.records import PAPER_ENVS, Catalog, Stat
from reports.common import MissingData
from reports.figures.regime import AT_BOUND, gather_regime
from reports.figures.selected import SelectedRow, gather_selected
from reports.figures.sensitivity import SensitivityRow, gather_sensitivity
from reports.figures.totals import TotalsRow, gather_totals

BEST_XI, BEST_FIXED = OPTUNA_BEST["autotune"], OPTUNA_BEST["fixed"]


@dataclass(frozen=True)
class Evidence:
    catalog: Catalog
    profile: str
    totals: dict[str, dict[str, TotalsRow]]
    """the confirmation runs' totals by env and method"""
    missing: str
    """the paper's envs without confirmation runs and the confirmation studies not yet complete, with the command
    that completes them ('' if none)"""
    at_bound: dict[str, float]
    """per env (and curriculum), the share of its auto-tuned confirmation epochs with N_e at a bound"""
    sensitivity: dict[str, SensitivityRow]
    """per env with an E5 study, each limited baseline's paired effect against the paper's counts"""
    selected: dict[str, SelectedRow]
    """per env with TPE studies, the best trial of each (whose value the confirmation's mean regresses from)"""


def gather_evidence(catalog: Catalog, profile: str) -> Evidence:
    try:
        rows = gather_totals(catalog, profile).rows
    except MissingData:
        rows = ()
    totals: dict[str, dict[str, TotalsRow]] = {}
    for row in rows:
        totals.setdefault(row.env, {})[row.method] = row
    absent = [env for env in PAPER_ENVS if env not in totals]
    notes = ([f"no confirmation runs of {', '.join(absent)}"] if absent else []) + not_done(catalog, profile, False)
    missing = (f"{'; '.join(notes)}: `make reproduce PROFILE={profile}` (or per env `make study ENV=... "
               f"PROFILE={profile}` then `make confirm ENV=... PROFILE={profile}`)") if notes else ""
    try:
        regime = gather_regime(catalog, profile).rows
    except MissingData:
        regime = ()
    shares = {r.env: r.bounds.share for r in regime if r.method in (BEST_XI, GIVEN["autotune"])}
    return Evidence(catalog, profile, totals, missing, shares, _rows(gather_sensitivity, catalog, profile),
                    _rows(gather_selected, catalog, profile))


def _rows(gather, catalog: Catalog, profile: str) -> dict:
    """A table's rows by env, none where its data is missing."""
    try:
        return {row.env: row for row in gather(catalog, profile).rows}
    except MissingData:
        return {}


def not_done(catalog: Catalog, profile: str, curricula: bool) -> list[str]:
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


def by_seed(row: TotalsRow, stat: Stat) -> dict:
    """One of a row's quantities, seed -> value."""
    return dict(zip(row.seeds, stat.values))


def bound_note(share: float | None) -> str:
    """A case's note where auto-tuning sat at a bound in most of its epochs."""
    return f" (auto-tuning's N_e at a bound in {share:.0%} of its epochs)" if share is not None and share > AT_BOUND else ""


def bounds_text(shares: dict[str, float], envs) -> str:
    """The claim's envs whose auto-tuned runs sat at a bound in most epochs, in words ('' if none)."""
    at = {env: shares[env] for env in envs if shares.get(env, 0) > AT_BOUND}
    return (f"On {', '.join(at)} auto-tuning's N_e sat at a bound in {', '.join(f'{s:.0%}' for s in at.values())} of "
            f"its epochs (more than {AT_BOUND:.0%}): there the verdict compares the bounds, not the method") if at else ""
