"""What the figures share: the mean ± std curve over runs and its panels, where a figure's data came from, the
confirmation runs most of them read, and the axis labels of image distances and counts.

Curves and tables are the mean and the sample standard deviation (over runs, ddof 1), each with the per-run values
behind it (reports.claims tests them); epochs are counted from 0 as the trainer stores them.
"""

from __future__ import annotations

import gc
from dataclasses import dataclass

import numpy as np
from statsmodels.stats.multitest import multipletests

from harness.definition import (COMMON_XI, GIVEN, LIMITED_BASELINES, OPTUNA_BEST, PBT_BEST, PBT_METHOD,
                                REEVALUATED_BEST, count_scale)
from harness.records import Catalog, Run, StudyRef, sample_std
from rig.conventions import IMAGE_SHAPE

METHODS = (OPTUNA_BEST["autotune"], OPTUNA_BEST["fixed"], PBT_BEST, PBT_METHOD, GIVEN["autotune"], GIVEN["fixed"],
           COMMON_XI, REEVALUATED_BEST["autotune"], REEVALUATED_BEST["fixed"], *(b.name for b in LIMITED_BASELINES))
"""the confirmation methods in the order of the paper's legend, with (beyond the paper) PBT's best schedule replayed and
its population, C7's common ξ and the re-evaluated picks"""
DISTANCE_UNITS = f"‖x_T − x_g‖₂ over {int(np.prod(IMAGE_SHAPE))} values in [0, 1]"
"""what an image distance is measured in, for every axis that shows one (with "lower is better")"""
DISTANCE_LABEL = f"eval image distance to goal, lower is better\n({DISTANCE_UNITS})"
COUNT_SERIES = (("n_e", "N_e", "env steps / epoch"), ("n_b", "N_b", "buffer capacity (transitions)"),
                ("n_theta", "N_θ", "gradient updates / epoch"))
"""(series key, name, axis label) of each of the three counts"""


ALPHA = 0.05
"""the level of every test of the claims and tables, its p Holm-adjusted over a claim's cases or a table's family"""


def holm(pvalues: list[float]) -> tuple[list[bool], list[float]]:
    """Which of `pvalues` Holm's step-down rejects at ALPHA, and the Holm-adjusted p-values."""
    # statsmodels' Holm ends with gc.collect(), a full collection of this process's heap (137 ms a call where torch,
    # Optuna and matplotlib are loaded); frozen objects are left out of it.
    gc.freeze()
    try:
        reject, adjusted, _, _ = multipletests(pvalues, alpha=ALPHA, method="holm")
    finally:
        gc.unfreeze()
    return list(reject), list(adjusted)


def paired(a: dict, b: dict) -> tuple[np.ndarray, np.ndarray]:
    """The values of the seeds both `a` and `b` (seed -> value) have, in seed order."""
    seeds = sorted(set(a) & set(b))
    return np.array([a[s] for s in seeds], dtype=float), np.array([b[s] for s in seeds], dtype=float)


class MissingData(Exception):
    """The DBs lack what a figure needs; the message says what, and the command that makes it."""


@dataclass(frozen=True)
class Source:
    """Where a figure's data came from."""

    profile: str
    studies: tuple[tuple[str, str], ...]
    """(DB, study name) of every study read"""
    notes: tuple[str, ...] = ()
    """parts left out for lack of data"""


@dataclass(frozen=True)
class Band:
    """One curve: mean and std over runs at every epoch."""

    key: str
    """a method name, an E1 setting or condition; reports.style labels and colours it"""
    x: tuple[int, ...]
    mean: tuple[float, ...]
    std: tuple[float, ...]
    runs: int
    values: tuple[tuple[float, ...], ...] = ()
    """each run's curve, in the order of `seeds`"""
    seeds: tuple[int | None, ...] = ()
    """each run's seed"""

    def spread(self, log: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The drawn line and its band's lower and upper edges: mean ∓ std, or for a log axis the geometric
        mean ÷ × the geometric std (ddof 1), which stays positive where mean − std would not."""
        if not log:
            mean, std = np.asarray(self.mean), np.asarray(self.std)
            return mean, mean - std, mean + std
        logs = np.log(np.asarray(self.values, dtype=float))
        centre, spread = logs.mean(axis=0), sample_std(logs)
        return np.exp(centre), np.exp(centre - spread), np.exp(centre + spread)


@dataclass(frozen=True)
class Panel:
    title: str
    ylabel: str
    bands: tuple[Band, ...]
    legend: bool = True
    """False for a panel that only shows the setting (E1's number of classes): steps, no legend entry"""
    log: bool = False
    """a log y axis (counts that span orders of magnitude)"""


@dataclass(frozen=True)
class BandFigure:
    """Panels of mean +- std curves over epochs (reports.draw.draw_bands)."""

    title: str
    panels: tuple[Panel, ...]
    ncols: int
    source: Source
    xlabel: str = "epoch"
    switches: tuple[tuple[int, str], ...] = ()
    """vertical lines (epoch, label) in every panel: a curriculum's env switches"""


def band(key: str, runs: list[Run], quantity: str) -> Band:
    """Mean and std of `quantity` over `runs`, epoch by epoch, over the epochs every run has."""
    values = [r.series[quantity] for r in runs]
    length = min(len(v) for v in values)
    stack = np.asarray([v[:length] for v in values], dtype=float)
    return Band(key, tuple(int(e) for e in runs[0].series["epoch"][:length]), tuple(stack.mean(axis=0).tolist()),
                tuple(sample_std(stack).tolist()), len(runs), tuple(map(tuple, stack.tolist())),
                tuple(r.seed for r in runs))


def by_method(runs: tuple[Run, ...]) -> dict[str, list[Run]]:
    """Runs grouped by method, in the paper's legend order, other methods after."""
    groups: dict[str, list[Run]] = {}
    for run in runs:
        groups.setdefault(run.method or "unknown", []).append(run)
    order = [m for m in METHODS if m in groups] + sorted(set(groups) - set(METHODS))
    return {m: groups[m] for m in order}


def with_series(runs: tuple[Run, ...], quantities: tuple[str, ...]) -> tuple[Run, ...]:
    """The runs that recorded every one of `quantities` (and their epochs)."""
    return tuple(r for r in runs if all(q in r.series and r.series[q] for q in ("epoch", *quantities)))


ConfirmRuns = dict[str, tuple[tuple[StudyRef, ...], tuple[Run, ...]]]
"""env -> (the studies read, their COMPLETE runs)"""


def confirm_runs(catalog: Catalog, profile: str, quantities: tuple[str, ...]) -> tuple[ConfirmRuns, list[str]]:
    """COMPLETE runs with `quantities` of every static env's confirm study, with the members of its PBT
    study where there is one (a third method), and notes on the empty ones."""
    studies = catalog.harness_studies(profile, "confirm", False)
    if not studies:
        raise MissingData(f"no confirmation study (`<env>-confirm-{profile}`) in the DBs; run "
                          f"`rig-autotune study --env ENV --profile {profile}`, then "
                          f"`rig-autotune confirm --env ENV --profile {profile}`")
    pbt = catalog.harness_studies(profile, "pbt", False)
    found, notes = {}, []
    for env, refs in studies.items():
        env_refs = (refs[0], *pbt.get(env, ())[:1])
        runs = tuple(run for ref in env_refs for run in with_series(ref.complete, quantities))
        if runs:
            found[env] = (env_refs, runs)
        else:
            notes.append(f"{env}: `{refs[0].name}` has no COMPLETE run yet")
    if not found:
        raise MissingData("; ".join(notes))
    return found, notes


def found_refs(found: ConfirmRuns) -> list[StudyRef]:
    return [ref for refs, _ in found.values() for ref in refs]


def source(profile: str, refs, notes=()) -> Source:
    return Source(profile, tuple((r.db, r.name) for r in refs), tuple(notes))


def count_label(what: str, profile: str) -> str:
    """A count's axis label, in the profile's units (the paper's × count_scale)."""
    return f"{what}\n({profile}'s counts: the paper's × {count_scale(profile):.3g})"
