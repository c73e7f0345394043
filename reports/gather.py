"""The gatherers: pure functions from the study DBs (a Catalog) to one figure's or table's data.

Each returns a frozen dataclass that `reports.draw` turns into a figure (or `reports.build` into a
Markdown table), or raises MissingData saying what is missing and which command makes it. Curves and
tables are the mean and the sample standard deviation (over runs, ddof 1), each with the per-run values
behind it (reports.claims tests them); epochs are counted from 0 as the trainer stores them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import gymnasium as gym
import numpy as np

from experiments.attrs import ROBOT_VARIABLES
from harness.choices import OBJECTIVES, cost_value
from harness.definition import (GIVEN, LIMITED_BASELINES, OPTUNA_BEST, PBT_BEST, PBT_METHOD, TPE_METHODS,
                                PaperResult, count_scale)
from harness.plan import DISTANCE_ONLY
from reports.catalog import Catalog, Run, StudyRef, complete_runs, load_trajectories, pruned_count
from rig.envs import CURRICULA, ENV_IDS
from rig.conventions import CONVENTIONS, IMAGE_SHAPE
from studies import load

PAPER_ENVS = ("push", "multipush", "nowall", "multiwall")
"""the paper's E2 environments, in its order; other envs with studies follow alphabetically"""
METHODS = (OPTUNA_BEST["autotune"], OPTUNA_BEST["fixed"], PBT_BEST, PBT_METHOD, GIVEN["autotune"], GIVEN["fixed"],
           *(b.name for b in LIMITED_BASELINES))
"""the confirmation methods in the order of the paper's legend, with PBT's best schedule replayed and its
population (beyond the paper)"""
COVERAGE_FRACTIONS = (0.4, 0.8)
"""the paper's coverage epochs, 20 and 40 of 50, as fractions of a run"""
DISTANCE_UNITS = f"‖x_T − x_g‖₂ over {int(np.prod(IMAGE_SHAPE))} values in [0, 1]"
"""what an image distance is measured in, for every axis that shows one (with "lower is better")"""
DISTANCE_LABEL = f"eval image distance to goal, lower is better\n({DISTANCE_UNITS})"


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
        centre, spread = logs.mean(axis=0), _sample_std(logs)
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
    """Panels of mean +- std curves over epochs."""

    title: str
    panels: tuple[Panel, ...]
    ncols: int
    source: Source
    xlabel: str = "epoch"
    switches: tuple[tuple[int, str], ...] = ()
    """vertical lines (epoch, label) in every panel: a curriculum's env switches"""


@dataclass(frozen=True)
class Paths:
    """One method's evaluation trajectories at one epoch (one run)."""

    method: str
    epoch: int
    seed: int
    positions: np.ndarray
    """(episodes, steps, 2) xy"""
    goals: np.ndarray
    """(episodes, 2) goal xy"""


@dataclass(frozen=True)
class CoverageFigure:
    env: str
    epochs: tuple[int, ...]
    cells: tuple[Paths, ...]
    """row-major: one row per epoch, one column per method"""
    methods: tuple[str, ...]
    robot: bool
    """end-effector positions in metres (robot) or the point's (navigation)"""
    source: Source


@dataclass(frozen=True)
class SchedulePanel:
    """One count over the epochs: PBT's members one line each, beside auto-tuning's mean +- std."""

    title: str
    ylabel: str
    members: tuple[tuple[tuple[int, ...], tuple[float, ...]], ...]
    """(epochs, counts) of each PBT member's final lineage"""
    autotune: Band | None
    """the auto-tuning confirmation runs' band, or None without them"""


@dataclass(frozen=True)
class ScheduleFigure:
    title: str
    panels: tuple[SchedulePanel, ...]
    source: Source


@dataclass(frozen=True)
class Stat:
    mean: float
    std: float
    """ddof 1"""
    values: tuple[float, ...] = ()
    """the runs' values behind the mean, in the order of their row's runs"""


@dataclass(frozen=True)
class TotalsRow:
    env: str
    method: str
    runs: int
    env_steps: Stat
    grad_updates: Stat
    capacity: Stat
    """N_b, the replay buffer's capacity (the paper's 'stored transitions'), mean over epochs"""
    peak_buffer: Stat
    """peak replay-buffer transitions (its occupancy, which follows from the env steps)"""
    mean_buffer: Stat
    """mean replay-buffer transitions over epochs"""
    binding: Stat
    """per run, the share of its epochs that ended with fewer transitions in the buffer than the run had collected
    (warm-up included): N_b had dropped some. Where it is 0, N_b changed nothing the run stored, nor its memory
    (the buffer's storage follows its contents)"""
    cpu_s: Stat
    objective: Stat
    """the trial value: mean eval image distance over the last epochs"""
    seeds: tuple[int | None, ...] = ()
    """each run's seed, in the order of every Stat's values"""


@dataclass(frozen=True)
class TotalsTable:
    rows: tuple[TotalsRow, ...]
    source: Source


@dataclass(frozen=True)
class Best:
    study: str
    complete: int
    pruned: int
    """trials stopped by the study's pruner: counted in its budget, in no curve"""
    budget: int
    params: dict
    value: float


@dataclass(frozen=True)
class SelectedRow:
    env: str
    fixed: Best | None
    autotune: Best | None
    paper: PaperResult | None


@dataclass(frozen=True)
class SelectedTable:
    rows: tuple[SelectedRow, ...]
    source: Source


@dataclass(frozen=True)
class Point:
    """A COMPLETE trial of a multi-objective study, in objective space."""

    number: int
    distance: float
    """its first value: the final image distance"""
    cost: float
    """its second value: the cost objective, in that objective's units"""
    params: Mapping


@dataclass(frozen=True)
class Front:
    """One multi-objective study's trials and their Pareto front."""

    key: str
    """the method of its trials (tpe-fixed, tpe-autotune); reports.style labels and colours it"""
    study: str
    budget: int
    trials: tuple[Point, ...]
    """every COMPLETE trial, by number"""
    front: tuple[Point, ...]
    """the non-dominated trials, by cost"""


@dataclass(frozen=True)
class Marker:
    """A confirmation method's mean and std over its runs, in the same objective space."""

    key: str
    """the method"""
    runs: int
    distance: Stat
    cost: Stat


@dataclass(frozen=True)
class ParetoPanel:
    env: str
    objective: str
    """the cost objective (harness.choices.OBJECTIVES)"""
    xlabel: str
    ylabel: str
    fronts: tuple[Front, ...]
    markers: tuple[Marker, ...]
    """the confirmation methods of `<env>-confirm-<profile>`, if any"""


@dataclass(frozen=True)
class ParetoFigure:
    title: str
    panels: tuple[ParetoPanel, ...]
    source: Source


# --- helpers ---------------------------------------------------------------------------------------

def _sample_std(values: np.ndarray) -> np.ndarray:
    """The std over runs (axis 0), ddof 1; nan for a single run, which has no spread to estimate."""
    return values.std(axis=0, ddof=1) if len(values) > 1 else np.full(values.shape[1:], np.nan)


def band(key: str, runs: list[Run], quantity: str) -> Band:
    """Mean and std of `quantity` over `runs`, epoch by epoch, over the epochs every run has."""
    values = [r.series[quantity] for r in runs]
    length = min(len(v) for v in values)
    stack = np.asarray([v[:length] for v in values], dtype=float)
    return Band(key, tuple(int(e) for e in runs[0].series["epoch"][:length]), tuple(stack.mean(axis=0).tolist()),
                tuple(_sample_std(stack).tolist()), len(runs), tuple(map(tuple, stack.tolist())),
                tuple(r.seed for r in runs))


def by_method(runs: tuple[Run, ...]) -> dict[str, list[Run]]:
    """Runs grouped by method, in the paper's legend order, other methods after."""
    groups: dict[str, list[Run]] = {}
    for run in runs:
        groups.setdefault(run.method or "unknown", []).append(run)
    order = [m for m in METHODS if m in groups] + sorted(set(groups) - set(METHODS))
    return {m: groups[m] for m in order}


def _env_order(envs) -> list[str]:
    return [e for e in PAPER_ENVS if e in envs] + sorted(set(envs) - set(PAPER_ENVS))


def objectives(ref: StudyRef) -> tuple[str, ...]:
    """What a harness study minimises (a plan stored before multi-objective studies: the distance)."""
    return tuple(ref.plan.get("objectives", DISTANCE_ONLY))


def harness_studies(catalog: Catalog, profile: str, kind: str, curricula: bool,
                     multi: bool = False) -> dict[str, list[StudyRef]]:
    """Harness studies of `kind` at `profile` by env: the static envs, or the curricula; single-objective
    ones, or with `multi` the multi-objective ones."""
    found: dict[str, list[StudyRef]] = {}
    for ref in catalog.select(lambda s: s.plan is not None and s.plan["kind"] == kind and s.plan["profile"] == profile):
        if (ref.plan["env"] in CURRICULA) == curricula and (len(objectives(ref)) > 1) == multi:
            found.setdefault(ref.plan["env"], []).append(ref)
    return {env: found[env] for env in _env_order(found)}


def _with_series(runs: tuple[Run, ...], quantities: tuple[str, ...]) -> tuple[Run, ...]:
    return tuple(r for r in runs if all(q in r.series and r.series[q] for q in ("epoch", *quantities)))


def _confirm_runs(catalog: Catalog, profile: str,
                  quantities: tuple[str, ...]) -> tuple[dict[str, tuple[tuple[StudyRef, ...], tuple[Run, ...]]], list[str]]:
    """COMPLETE runs with `quantities` of every static env's confirm study, with the members of its PBT
    study where there is one (a third method), and notes on the empty ones."""
    studies = harness_studies(catalog, profile, "confirm", False)
    if not studies:
        raise MissingData(f"no confirmation study (`<env>-confirm-{profile}`) in the DBs; run "
                          f"`rig-autotune study --env ENV --profile {profile}`, then "
                          f"`rig-autotune confirm --env ENV --profile {profile}`")
    pbt = harness_studies(catalog, profile, "pbt", False)
    found, notes = {}, []
    for env, refs in studies.items():
        env_refs = (refs[0], *pbt.get(env, ())[:1])
        runs = tuple(run for ref in env_refs for run in _with_series(complete_runs(ref), quantities))
        if runs:
            found[env] = (env_refs, runs)
        else:
            notes.append(f"{env}: `{refs[0].name}` has no COMPLETE run yet")
    if not found:
        raise MissingData("; ".join(notes))
    return found, notes


def _found_refs(found: dict) -> list[StudyRef]:
    return [ref for refs, _ in found.values() for ref in refs]


def _source(profile: str, refs, notes=()) -> Source:
    return Source(profile, tuple((r.db, r.name) for r in refs), tuple(notes))


def is_robot(env: str) -> bool:
    """Whether an env's positions are a robot's end effector (metres)."""
    stages = [name for _, name in CURRICULA.get(env, ((0, env),))]
    return all(name in ENV_IDS and gym.spec(ENV_IDS[name]).entry_point.startswith("rig.envs.robot") for name in stages)


# --- E2: comparison, counts, totals, selected values -------------------------------------------------

def gather_comparison(catalog: Catalog, profile: str) -> BandFigure:
    """Paper Fig. ablation: eval image distance per method, one panel per env (confirmation runs)."""
    found, notes = _confirm_runs(catalog, profile, ("image_distance",))
    panels = tuple(Panel(env, DISTANCE_LABEL, tuple(band(m, rs, "image_distance")
                                                                for m, rs in by_method(runs).items()))
                   for env, (_, runs) in found.items())
    return BandFigure("Evaluation image distance: Optuna with and without auto-tuning, and limited baselines",
                      panels, ncols=min(4, len(panels)), source=_source(profile, _found_refs(found), notes))


COUNT_SERIES = (("n_e", "N_e", "env steps / epoch"), ("n_b", "N_b", "buffer capacity (transitions)"),
                ("n_theta", "N_θ", "gradient updates / epoch"))


def count_label(what: str, profile: str) -> str:
    """A count's axis label, in the profile's units (the paper's × count_scale)."""
    return f"{what}\n({profile}'s counts: the paper's × {count_scale(profile):.3g})"


def gather_counts(catalog: Catalog, profile: str) -> BandFigure:
    """N_e, N_b and N_theta each method used over the epochs, one row of three panels per env."""
    keys = tuple(k for k, _, _ in COUNT_SERIES)
    found, notes = _confirm_runs(catalog, profile, keys)
    panels = tuple(Panel(f"{env}: {name}", count_label(ylabel, profile),
                         tuple(band(m, rs, key) for m, rs in by_method(runs).items()),
                         log=True)
                   for env, (_, runs) in found.items() for key, name, ylabel in COUNT_SERIES)
    return BandFigure(f"N_e, N_b and N_θ per epoch at profile {profile} (the paper's counts × {count_scale(profile):.3g})",
                      panels, ncols=3,
                      source=_source(profile, _found_refs(found), notes))


def _stat(values) -> Stat:
    values = np.asarray(values, dtype=float)
    return Stat(float(values.mean()), float(_sample_std(values)), tuple(values.tolist()))


def gather_totals(catalog: Catalog, profile: str) -> TotalsTable:
    """The totals of every confirmation method: env steps, gradient updates, buffer capacity, occupancy and whether
    the capacity bound, CPU."""
    found, notes = _confirm_runs(catalog, profile, ("n_b", "buffer_size", "env_steps"))
    rows = []
    for env, (_, runs) in found.items():
        for method, group in by_method(tuple(r for r in runs if r.cost)).items():
            cost = lambda key: _stat([r.cost[key] for r in group])  # noqa: E731
            binding = [np.mean(np.asarray(r.series["buffer_size"])
                               < r.attrs["config"]["warmup_steps"] + np.asarray(r.series["env_steps"])) for r in group]
            rows.append(TotalsRow(env, method, len(group), cost("env_steps"), cost("grad_updates"),
                                  _stat([np.mean(r.series["n_b"]) for r in group]),
                                  cost("peak_buffer_transitions"), cost("mean_buffer_transitions"), _stat(binding),
                                  cost("cpu_s"), _stat([r.value for r in group]), tuple(r.seed for r in group)))
    if not rows:
        raise MissingData("the confirmation runs carry no cost totals")
    return TotalsTable(tuple(rows), _source(profile, _found_refs(found), notes))


def gather_schedules(catalog: Catalog, profile: str) -> ScheduleFigure:
    """The counts PBT's members used over the epochs (exploit and explore change them) beside the ones
    auto-tuning's confirmation runs used (the rule changes them), one row of three panels per env."""
    studies = harness_studies(catalog, profile, "pbt", False)
    keys = tuple(k for k, _, _ in COUNT_SERIES)
    panels, refs, notes = [], [], []
    for env, pbt_refs in studies.items():
        members = _with_series(complete_runs(pbt_refs[0]), keys)
        if not members:
            notes.append(f"{env}: `{pbt_refs[0].name}` has no COMPLETE member yet")
            continue
        refs.append(pbt_refs[0])
        confirm = harness_studies(catalog, profile, "confirm", False).get(env, ())[:1]
        refs += confirm
        autotune = [r for r in _with_series(complete_runs(confirm[0]), keys) if r.method in
                    (OPTUNA_BEST["autotune"], GIVEN["autotune"])] if confirm else []
        if not autotune:
            notes.append(f"{env}: no auto-tuning confirmation run to draw beside PBT")
        for key, name, ylabel in COUNT_SERIES:
            panels.append(SchedulePanel(
                f"{env}: {name}", count_label(ylabel, profile),
                tuple((tuple(map(int, m.series["epoch"])), tuple(map(float, m.series[key]))) for m in members),
                band(autotune[0].method, autotune, key) if autotune else None))
    if not panels:
        raise MissingData(f"no PBT study (`<env>-pbt-{profile}`) with a COMPLETE member in the DBs; "
                          f"run `rig-autotune pbt --env ENV --profile {profile}`" + (f" ({'; '.join(notes)})" if notes else ""))
    return ScheduleFigure(f"Counts per epoch at profile {profile}: PBT's members (one line each, its final lineage) "
                          f"beside auto-tuning's (mean ± std)", tuple(panels), _source(profile, refs, notes))


def _paper(env: str) -> PaperResult | None:
    try:
        return load(env).paper
    except ValueError:  # an env without a definition in studies/: no paper values
        return None


def gather_selected(catalog: Catalog, profile: str) -> SelectedTable:
    """The best trial of each env's two TPE studies, next to the paper's values."""
    studies = harness_studies(catalog, profile, "tpe", False)
    if not studies:
        raise MissingData(f"no TPE study (`<env>-fixed-{profile}`, `<env>-autotune-{profile}`) in the DBs; "
                          f"run `rig-autotune study --env ENV --profile {profile}`")
    rows, refs = [], []
    for env, env_refs in studies.items():
        best = {}
        for ref in env_refs:
            refs.append(ref)
            runs = complete_runs(ref)
            if runs:
                top = min(runs, key=lambda r: r.value)
                best[ref.plan["mode"]] = Best(ref.name, len(runs), pruned_count(ref), ref.plan["budget"],
                                              dict(top.params), top.value)
        rows.append(SelectedRow(env, best.get("fixed"), best.get("autotune"), _paper(env)))
    return SelectedTable(tuple(rows), _source(profile, refs))


def gather_tpe_studies(catalog: Catalog, profile: str) -> tuple[StudyRef, ...]:
    """The TPE studies whose history and importances Optuna plots, each with a COMPLETE trial."""
    refs = [ref for refs in harness_studies(catalog, profile, "tpe", False).values() for ref in refs]
    refs += [ref for refs in harness_studies(catalog, profile, "tpe", True).values() for ref in refs]
    with_trials = tuple(ref for ref in refs if complete_runs(ref))
    if not with_trials:
        raise MissingData(f"no TPE study with a COMPLETE trial at profile {profile}; "
                          f"run `rig-autotune study --env ENV --profile {profile}`")
    return with_trials


# --- beyond the paper: Pareto fronts of distance and cost ------------------------------------------------

def non_dominated(points: tuple[Point, ...]) -> tuple[Point, ...]:
    """The points no other point dominates (no worse in both objectives, better in one), by cost."""
    def dominates(q: Point, p: Point) -> bool:
        return q.cost <= p.cost and q.distance <= p.distance and (q.cost, q.distance) != (p.cost, p.distance)

    return tuple(sorted((p for p in points if not any(dominates(q, p) for q in points)),
                        key=lambda p: (p.cost, p.distance)))


def cost_axis(objective: str, profile: str) -> str:
    """The cost axis's label; for the counts, how the profile's relate to the paper's units."""
    if objective == "cost":
        return f"{OBJECTIVES[objective]}\n(the {profile} profile's counts / {count_scale(profile):.3g})"
    return f"{OBJECTIVES[objective]} per run"


def gather_pareto(catalog: Catalog, profile: str) -> ParetoFigure:
    """The Pareto fronts of each env's multi-objective studies (fixed counts and auto-tuning, one panel
    per env and cost objective), with the confirmation methods' mean distance and cost as points."""
    studies = harness_studies(catalog, profile, "tpe", False, multi=True)
    if not studies:
        raise MissingData(f"no multi-objective study (`<env>-fixed-mo-cost-{profile}`) in the DBs; run "
                          f"`rig-autotune study --env ENV --profile {profile} --objectives distance,cost`")
    try:
        confirms, notes = _confirm_runs(catalog, profile, ())
    except MissingData as error:
        confirms, notes = {}, [f"no confirmation runs drawn as points: {error}"]
    panels, refs = [], []
    for env, env_refs in studies.items():
        for objective in dict.fromkeys(objectives(ref)[1] for ref in env_refs):
            fronts = []
            for ref in (r for r in env_refs if objectives(r)[1] == objective):
                refs.append(ref)
                points = tuple(Point(r.number, r.values[0], r.values[1], dict(r.params)) for r in complete_runs(ref))
                if points:
                    fronts.append(Front(TPE_METHODS[ref.plan["mode"]], ref.name, ref.plan["budget"], points,
                                        non_dominated(points)))
                else:
                    notes.append(f"`{ref.name}` has no COMPLETE trial yet")
            if not fronts:
                continue
            markers = ()
            if env in confirms:
                confirm_refs, runs = confirms[env]  # with the PBT study's members, a third method's point
                refs.extend(confirm_refs)
                markers = tuple(Marker(m, len(rs), _stat([r.value for r in rs]),
                                       _stat([cost_value(objective, r.cost, profile) for r in rs]))
                                for m, rs in by_method(tuple(r for r in runs if r.cost)).items())
            panels.append(ParetoPanel(env, objective, cost_axis(objective, profile),
                                      f"{OBJECTIVES['distance']}, lower is better\n(mean eval image distance, last "
                                      f"{env_refs[0].plan['objective_epochs']} epochs;\n{DISTANCE_UNITS})",
                                      tuple(fronts), markers))
    if not panels:
        raise MissingData("; ".join(notes))
    return ParetoFigure("Multi-objective TPE: Pareto fronts of image distance and cost, fixed counts and "
                        "auto-tuning; confirmation runs as mean ± std", tuple(panels),
                        _source(profile, list(dict.fromkeys(refs)), notes))


# --- E3: coverage ----------------------------------------------------------------------------------

def coverage_epochs(epochs: int) -> tuple[int, ...]:
    """The paper's epochs 20 and 40 of 50, scaled to a run of `epochs` (0-based, distinct)."""
    return tuple(sorted({min(epochs - 1, round(f * epochs)) for f in COVERAGE_FRACTIONS}))


def gather_coverage(catalog: Catalog, profile: str, env: str) -> CoverageFigure:
    """Paper Fig. coverage: each method's eval trajectories at two epochs, from its lowest-seed run."""
    studies = harness_studies(catalog, profile, "confirm", env in CURRICULA).get(env)
    if not studies:
        raise MissingData(f"no confirmation study `{env}-confirm-{profile}` in the DBs; "
                          f"run `rig-autotune confirm --env {env} --profile {profile}`")
    ref = studies[0]
    runs = [r for r in complete_runs(ref) if r.trajectories_artifact]
    if not runs:
        raise MissingData(f"`{ref.name}` has no COMPLETE run with a trajectories artifact")
    first = {m: min(rs, key=lambda r: r.seed) for m, rs in by_method(tuple(runs)).items()}
    arrays, notes = {}, []
    for method, run in first.items():
        try:
            arrays[method] = (run, load_trajectories(ref, run.trajectories_artifact))
        except ValueError as error:
            notes.append(f"{method}: {error}")
    if not arrays:
        raise MissingData("; ".join(notes))
    epochs = coverage_epochs(min(len(a["epoch"]) for _, a in arrays.values()))
    # drawn in the x, y plane, whatever the dimension of a user env's positions
    cells = tuple(Paths(m, e, run.seed, a["positions"][e][..., :2], a["goal_positions"][e][..., :2])
                  for e in epochs for m, (run, a) in arrays.items())
    return CoverageFigure(env, epochs, cells, tuple(arrays), is_robot(env), _source(profile, [ref], notes))


def coverage_envs(catalog: Catalog, profile: str) -> tuple[str, ...]:
    """The static envs with a confirmation study at `profile`, push (the paper's) first."""
    return tuple(harness_studies(catalog, profile, "confirm", False))


# --- E4: curricula ---------------------------------------------------------------------------------

def gather_curriculum(catalog: Catalog, profile: str, curriculum: str) -> BandFigure:
    """Paper Fig. curriculum: N_e (= N_theta under auto-tuning), N_b and the eval image distance over
    the epochs of a curriculum's confirmation runs, with its env switches marked."""
    quantities = ("env", "n_e", "n_b", "image_distance")
    studies = harness_studies(catalog, profile, "confirm", True).get(curriculum)
    if not studies:
        raise MissingData(f"no confirmation study `{curriculum}-confirm-{profile}` in the DBs; run "
                          f"`rig-autotune confirm --env {curriculum} --profile {profile}` (its given values "
                          f"need no TPE study)")
    ref = studies[0]
    runs = _with_series(complete_runs(ref), quantities)
    if not runs:
        raise MissingData(f"`{ref.name}` has no COMPLETE run yet")
    stages = runs[0].series["env"]
    switches = tuple((int(e), stages[i]) for i, e in enumerate(runs[0].series["epoch"])
                     if i == 0 or stages[i] != stages[i - 1])
    groups = by_method(runs)
    panels = tuple(Panel(title, label, tuple(band(m, rs, key) for m, rs in groups.items()))
                   for key, title, label in (("n_e", "N_e (= N_θ under auto-tuning)",
                                              count_label("env steps / epoch", profile)),
                                             ("n_b", "N_b", count_label("buffer capacity (transitions)", profile)),
                                             ("image_distance", "performance", DISTANCE_LABEL)))
    return BandFigure(f"{curriculum}: " + " → ".join(f"{name} (epoch {e})" for e, name in switches),
                      panels, ncols=3, source=_source(profile, [ref]), switches=switches[1:])


# --- E1: ELBO vs diversity ---------------------------------------------------------------------------

_W = f"{CONVENTIONS['reference'].test_weight:g}"
ELBO_UNITS = f"{_W}·SSE + β·KL"
"""L in the reference's units on an axis (rig.vae: SSE over an image's values, KL in nats, test-image means)"""
ELBO_TERMS = (("neg_elbo", "−β-ELBO", f"L = {ELBO_UNITS}"), ("kl", "KL[q(z|x) ‖ p(z)]", "KL (nats)"),
              ("recon", "−log p(x|z) (SSE)", f"{_W}·SSE"))
"""(series key, panel title, axis label) of the E1 class figure's terms"""


def setting_key(beta: float, latent_dim: int) -> str:
    return f"β={beta:g}, z={latent_dim}"


def robot_key(variable: str, value: float) -> str:
    return {"camera_elevation": f"elevation {value:g}°", "workspace_scale": f"workspace ×{value:g}"}[variable]


def _elbo_studies(catalog: Catalog, profile: str, part: str) -> tuple[StudyRef, ...]:
    return catalog.select(lambda s: s.elbo is not None and s.elbo["part"] == part and s.elbo["profile"] == profile)


def stage_ends(classes) -> tuple[int, int, int]:
    """The epochs that end the first stage, the largest stage (all classes) and the run, from the
    number of classes per epoch."""
    classes = list(classes)
    first = classes.index(classes[0] + 1) - 1 if classes[0] + 1 in classes else 0
    return first, len(classes) - 1 - classes[::-1].index(max(classes)), len(classes) - 1


def gather_elbo_classes(catalog: Catalog, profile: str) -> tuple[BandFigure, ...]:
    """Paper Fig. explain_kl_change, one figure per dataset study: the number of classes in the data,
    and the test -beta-ELBO, KL and -log p per (beta, z) over the epochs of the class curriculum."""
    figures = []
    for ref in _elbo_studies(catalog, profile, "classes"):
        runs = _with_series(complete_runs(ref), ("classes", "neg_elbo", "kl", "recon"))
        if not runs:
            continue
        groups: dict[str, list[Run]] = {}
        for run in sorted(runs, key=lambda r: (-r.params["beta"], -r.params["latent_dim"])):
            groups.setdefault(setting_key(run.params["beta"], run.params["latent_dim"]), []).append(run)
        classes = band("classes in the data", runs, "classes")
        panels = (Panel("class curriculum", "classes", (classes,), legend=False),
                  *(Panel(title, label, tuple(band(k, rs, q) for k, rs in groups.items()))
                    for q, title, label in ELBO_TERMS))
        attrs = ref.elbo
        figures.append(BandFigure(
            f"{attrs['description']}: {attrs['train_per_class']} train / {attrs['test_per_class']} test images per "
            f"class and stage, blanks for absent classes, {attrs['stage_epochs']} epochs per stage",
            panels, ncols=2, source=_source(profile, [ref])))
    if not figures:
        raise MissingData(f"no E1 class-curriculum study with a COMPLETE trial at profile {profile}; "
                          f"run `make elbo-diversity PROFILE={profile}`")
    return tuple(figures)


ROBOT_PANELS = {"camera_elevation": "Sim: camera angles", "workspace_scale": "Sim: workspace"}
"""the paper's panel title of each E1 robot variable"""


def gather_elbo_robot(catalog: Catalog, profile: str) -> BandFigure:
    """Paper Fig. explain_elbo_on_RIG (simulated panels): test -beta-ELBO on reach goal images over the
    VAE's epochs, one curve per camera elevation and per workspace size."""
    panels, refs, notes = [], [], []
    found = {ref.elbo["variable"]: ref for ref in _elbo_studies(catalog, profile, "robot")}
    for variable in ROBOT_VARIABLES:
        ref = found.get(variable)
        runs = _with_series(complete_runs(ref), ("neg_elbo",)) if ref else ()
        if not runs:
            notes.append(f"no COMPLETE run of reach with varied {variable} at profile {profile}")
            continue
        refs.append(ref)
        groups: dict[str, list[Run]] = {}
        for run in sorted(runs, key=lambda r: r.params[variable]):
            groups.setdefault(robot_key(variable, run.params[variable]), []).append(run)
        # log: the first epochs are ten times the converged values
        panels.append(Panel(ROBOT_PANELS[variable], f"test −β-ELBO\n({ELBO_UNITS})",
                            tuple(band(k, rs, "neg_elbo") for k, rs in groups.items()), log=True))
    if not panels:
        raise MissingData(f"no E1 robot study with a COMPLETE trial at profile {profile}; "
                          f"run `make elbo-diversity PROFILE={profile}`")
    attrs = refs[0].elbo
    return BandFigure(f"reach goal images: {attrs['images']} per condition (90/10 split), β={attrs['beta']:g}, "
                      f"z={attrs['latent_dim']}", tuple(panels), ncols=len(panels),
                      source=_source(profile, refs, notes), xlabel="VAE epoch")


# --- the auto-tuner's regime: N_e at its bounds, L against the paper profile's -----------------------

AT_BOUND = 0.5
"""auto-tuned runs with N_e at a bound in more than this share of their epochs: a comparison with them
compares the bounds (n_min, n_max), not the method"""


@dataclass(frozen=True)
class Bounds:
    """How often a run's N_e sat at the rule's clips, its first epoch left out (its counts are the
    configured defaults, not the rule's)."""

    floor: int
    """epochs with N_e at n_min"""
    cap: int
    """epochs with N_e at n_max"""
    epochs: int
    """the epochs counted"""

    @classmethod
    def of(cls, n_e: Sequence[int], config: Mapping) -> Bounds:
        tuned = list(n_e)[1:]
        return cls(sum(n == config["n_min"] for n in tuned), sum(n == config["n_max"] for n in tuned), len(tuned))

    def __add__(self, other: Bounds) -> Bounds:
        return Bounds(self.floor + other.floor, self.cap + other.cap, self.epochs + other.epochs)

    @property
    def share(self) -> float:
        """the share of the epochs counted at either bound"""
        return (self.floor + self.cap) / self.epochs if self.epochs else float("nan")


@dataclass(frozen=True)
class RegimeRun:
    """experiments.elbo_regime's autotune run of one env at one profile, at the paper's ξ."""

    env: str
    profile: str
    study: str
    xi: float
    seed: int
    planned_epochs: int
    """the profile's epochs: epoch j ends the fraction (j + 1) / planned_epochs of the run"""
    pretrain: float
    """L after pretraining"""
    epochs: tuple[int, ...]
    neg_elbo: tuple[float, ...]
    """L after each epoch stored"""
    bounds: Bounds
    cpu_s: float
    peak_rss_mb: float
    cpu: str
    """the CPU's name"""

    def l_at(self, fraction: float) -> float | None:
        """L at `fraction` of the run, linear between its points (0: after pretraining, (j + 1) / planned_epochs:
        after epoch j); None past the epochs stored."""
        xs = [0.0, *((e + 1) / self.planned_epochs for e in self.epochs)]
        return float(np.interp(fraction, xs, [self.pretrain, *self.neg_elbo])) if fraction <= xs[-1] + 1e-9 else None


def regime_runs(catalog: Catalog, profile: str) -> dict[str, RegimeRun]:
    """The elbo-regime runs at `profile` by env, each env's longest (most epochs stored)."""
    found: dict[str, RegimeRun] = {}
    for ref in catalog.select(lambda s: s.regime is not None and s.regime.get("profile") == profile):
        for run in complete_runs(ref):
            a, series = run.attrs, run.series
            if found.get(a["env"]) and len(found[a["env"]].epochs) >= len(series["epoch"]):
                continue
            found[a["env"]] = RegimeRun(a["env"], profile, ref.name, a["xi"], a["seed"], a["planned_epochs"],
                                        a["pretrain"]["neg_elbo"], tuple(series["epoch"]), tuple(series["neg_elbo"]),
                                        Bounds.of(series["n_e"], a["config"]), a["cost"]["cpu_s"],
                                        a["cost"]["peak_rss_mb"], a.get("cpu", "unknown"))
    return {env: found[env] for env in _env_order(found)}


@dataclass(frozen=True)
class RegimeRow:
    """One auto-tuned method's runs of one env or curriculum: how often the rule's N_e sat at a bound."""

    env: str
    method: str
    study: str
    runs: int
    bounds: Bounds
    """summed over the runs"""
    pretrain: Stat | None
    """L after pretraining (the trials' `pretrain` attribute), None where the runs lack it"""
    paper_pretrain: float | None
    """L after pretraining of the paper profile's elbo-regime run of the env, None without one"""


@dataclass(frozen=True)
class RegimeTable:
    rows: tuple[RegimeRow, ...]
    source: Source


def gather_regime(catalog: Catalog, profile: str) -> RegimeTable:
    """Per env and auto-tuned method (the confirmation's best or given ξ, the TPE studies over ξ, the
    curricula's ξ runs): the share of epochs whose N_e sat at a bound, and L after pretraining beside the
    paper profile's."""
    paper = regime_runs(catalog, "paper")
    groups: list[tuple[str, str, StudyRef, tuple[Run, ...]]] = []
    for curricula in (False, True):
        for env, refs in harness_studies(catalog, profile, "confirm", curricula).items():
            tuned = tuple(r for r in complete_runs(refs[0]) if r.attrs.get("mode") == "autotune")
            groups += [(env, method, refs[0], tuple(runs)) for method, runs in by_method(tuned).items()]
    for multi in (False, True):
        for env, refs in harness_studies(catalog, profile, "tpe", False, multi).items():
            groups += [(env, TPE_METHODS["autotune"], ref, complete_runs(ref)) for ref in refs
                       if ref.plan["mode"] == "autotune"]
    order = {env: i for i, env in enumerate(dict.fromkeys(env for env, *_ in groups))}
    rows, refs = [], []
    for env, method, ref, runs in sorted(groups, key=lambda g: order[g[0]]):  # stable: confirmation first
        runs = tuple(r for r in _with_series(runs, ("n_e",)) if "config" in r.attrs)
        if not runs:
            continue
        refs.append(ref)
        pretrained = [r.attrs["pretrain"]["neg_elbo"] for r in runs if "pretrain" in r.attrs]
        rows.append(RegimeRow(env, method, ref.name, len(runs),
                              sum((Bounds.of(r.series["n_e"], r.attrs["config"]) for r in runs), Bounds(0, 0, 0)),
                              _stat(pretrained) if pretrained else None,
                              paper[env].pretrain if env in paper else None))
    if not rows:
        raise MissingData(f"no auto-tuned run at profile {profile} (a confirmation study's, or a TPE study's over "
                          f"ξ); run `rig-autotune study --env ENV --profile {profile}`")
    return RegimeTable(tuple(rows), _source(profile, list(dict.fromkeys(refs))))


@dataclass(frozen=True)
class RegimeStage:
    """One point of the paper profile's run, and the profile's L at the same fraction of its own run."""

    name: str
    fraction: float
    paper: float | None
    """None without a paper-profile run (its one stage is then after pretraining)"""
    own: float | None
    """None without a run at the profile, or past the epochs it has stored"""


@dataclass(frozen=True)
class RegimeEnv:
    env: str
    paper: RegimeRun | None
    own: RegimeRun | None
    """the report profile's run"""
    stages: tuple[RegimeStage, ...]
    """after pretraining and after each stored paper epoch"""


@dataclass(frozen=True)
class RegimeComparison:
    profile: str
    envs: tuple[RegimeEnv, ...]
    source: Source


def gather_elbo_regime(catalog: Catalog, profile: str) -> RegimeComparison:
    """experiments.elbo_regime's runs: per env, L after pretraining and over the run at `profile` against the
    paper profile's at the same fraction of the run, and the runs' clipped epochs and costs."""
    paper, own = regime_runs(catalog, "paper"), regime_runs(catalog, profile)
    if not paper and not own:
        raise MissingData(f"no elbo-regime study (`elbo-regime-paper`, `elbo-regime-{profile}`) in the DBs; run "
                          f"`python -m experiments.elbo_regime --profile paper` and `--profile {profile}`")
    envs = []
    for env in _env_order(set(paper) | set(own)):
        p, o = paper.get(env), own.get(env)
        points = [("after pretraining", 0.0, p and p.pretrain)] + ([
            (f"paper epoch {e} ({(e + 1) / p.planned_epochs:.0%})", (e + 1) / p.planned_epochs, l)
            for e, l in zip(p.epochs, p.neg_elbo)] if p else [])
        stages = tuple(RegimeStage(name, fraction, value, o and o.l_at(fraction)) for name, fraction, value in points)
        envs.append(RegimeEnv(env, p, o, stages))
    refs = {run.study for runs in (paper, own) for run in runs.values()}
    notes = [f"no run at profile {name} of {', '.join(e.env for e in envs if getattr(e, attr) is None)}"
             for name, attr in (("paper", "paper"), (profile, "own")) if any(getattr(e, attr) is None for e in envs)]
    return RegimeComparison(profile, tuple(envs), _source(profile, [r for r in catalog.studies if r.name in refs],
                                                          notes))
