"""Creates (or finds) the studies before any worker starts: the two TPE studies, the confirmation and
sensitivity (E5) studies with their planned runs, and after a search the companion study of its best trials'
reruns (harness.reevaluate). Reruns find what exists and add only what is missing.

A multi-objective TPE study (distance and a cost) is a study of its own name (harness.plan.study_name)
with one direction per objective and the objectives' names as metric names, which optuna-dashboard
shows on its Pareto-front plot. Its workers sample with Optuna's multi-objective TPE (harness.worker).

Before workers start on a search over xi, `check_xi_range` pretrains the search's shared VAE (which its
trials then find in the cache) and refuses a search whose xi range the clips mostly decide.

Confirmation, sensitivity and re-evaluation runs are enqueued trials (`enqueue_trial`, one function for all:
`_plan_runs`): their parameters are fixed, their user attributes say method, mode and seed, and the workers take
them as WAITING trials; TPE never samples in such a study.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass

import optuna
from optuna.trial import TrialState

from harness.choices import OBJECTIVES, Pruner
from harness.definition import (COMMON_XI, GIVEN, OPTUNA_BEST, PBT_BEST, PBT_METHOD, REEVALUATED_BEST, REPEATS, Counts,
                                Mode, StudyDefinition, count_scale, scaled_epochs, sensitivity_methods)
from harness.plan import DISTANCE_ONLY, PLAN_ATTR, Kind, StudyPlan, Tally, study_name
from harness.reevaluate import reevaluate_name, reevaluated_pick
from harness.storage import StorageTarget, load_study
from rig.config import REGIME_PROFILES, make_config


def prepare_tpe(target: StorageTarget, definition: StudyDefinition, modes: list[Mode], profile: str,
                budget: int, heartbeat_s: int, objectives: tuple[str, ...] = DISTANCE_ONLY,
                bf16: bool = False, pruner: Pruner = "none") -> list[str]:
    """The TPE studies' names; each is created once, with its plan. A rerun may change only the budget.
    `pruner`: none for multi-objective studies (harness.choices.check_pruner)."""
    plans = {study_name(definition.env, mode, profile, objectives):
             StudyPlan.create(definition, "tpe", mode, profile, budget, heartbeat_s, objectives, bf16, pruner)
             for mode in modes}
    storage = target.open()
    with target.lock().held():
        stored = {name: _stored_plan(storage, name, plan) for name, plan in plans.items()}
        for name, plan in plans.items():
            if stored[name] is None:
                study = optuna.create_study(study_name=name, storage=storage, directions=["minimize"] * len(objectives))
                study.set_metric_names([OBJECTIVES[o] for o in objectives])
                study.set_user_attr(PLAN_ATTR, plan.to_attr())
            elif stored[name].budget != budget:  # --trials extends (or ends) a study
                load_study(storage, name).set_user_attr(PLAN_ATTR, dataclasses.replace(stored[name],
                                                                                       budget=budget).to_attr())
                _say_budget(name, stored[name].budget, budget, "COMPLETE trials")
            target.record_artifacts(load_study(storage, name))
    return list(plans)


def check_xi_range(target: StorageTarget, plan: StudyPlan, threads: int, device: str) -> str:
    """Pretrains the search's shared VAE (into the study's cache, where its trials find it) and says what
    the rule makes of its L (xi_range_line)."""
    from rig.trainer import pretrain

    config = make_config(plan.profile, env=plan.env, mode="autotune", seed=plan.seed, vae_seed=plan.vae_seed,
                         threads=threads, device=device, vae_bf16=plan.bf16)
    return xi_range_line(pretrain(config, target.pretrain_cache()).neg_elbo, plan)


def xi_range_line(neg_elbo: float, plan: StudyPlan) -> str:
    """One line on L after pretraining and the share of plan.xi in which N_e sits at a bound; ValueError
    when that share is over half at a profile meant to be in the paper's regime: the search would then
    compare the bounds rather than the method."""
    from rig.calibrate import clipped_share

    share = clipped_share(neg_elbo, make_config(plan.profile), plan.xi)
    line = (f"{plan.env} at {plan.profile}: L = {neg_elbo:,.0f} after pretraining, so N_e sits at a bound for "
            f"{share:.0%} of xi in [{plan.xi[0]:g}, {plan.xi[1]:g}]")
    if share > 0.5 and plan.profile in REGIME_PROFILES:
        raise ValueError(f"{line}: a search over xi would mostly compare the bounds (see `rig-autotune calibrate`); "
                         f"--force runs it anyway")
    return line


@dataclass(frozen=True)
class PlannedMethod:
    """A method of a planned study (confirmation, sensitivity): what it runs at each seed."""

    method: str
    """the method user attribute of its runs"""
    mode: Mode
    """fixed or autotune"""
    params: dict
    """its trials' parameters: N_e, N_b, N_theta in the paper's units, or xi"""
    schedule: list[list[int]] | None = None
    """a replayed PBT lineage's counts of every epoch (paper units), else None"""


def prepare_confirm(target: StorageTarget, definition: StudyDefinition, profile: str, seeds: int,
                    heartbeat_s: int, bf16: bool = False, methods: tuple[str, ...] = (),
                    common_xi: float | None = None, reevaluated: bool = False) -> str:
    """The confirmation study's name, with every planned run enqueued: for each seed, the best values of
    both TPE studies (which must have reached their budgets) or the definition's given values, each
    limited baseline, and where the storage holds the env's PBT study its best member's schedule
    (pbt-best); with `common_xi` (harness.common_xi) that xi too (common-xi); with `reevaluated` each TPE
    study's re-evaluated pick where it has one (harness.reevaluate); only `methods` of those where it names
    some. A study confirmed before the PBT study existed, or for fewer methods, gains the runs on a rerun."""
    storage = target.open()
    if definition.given is not None:
        names = GIVEN
        values = {"fixed": _params(definition.given.counts), "autotune": {"xi": definition.given.xi}}
    else:
        names = OPTUNA_BEST
        values = {mode: _best_params(storage, study_name(definition.env, mode, profile), definition, profile)
                  for mode in ("fixed", "autotune")}
    planned = [PlannedMethod(names[mode], mode, values[mode]) for mode in ("fixed", "autotune")]
    planned += [PlannedMethod(b.name, "fixed", _params(b.counts)) for b in definition.baselines]
    pbt = _pbt_best(storage, definition, profile)
    planned += [PlannedMethod(PBT_BEST, "fixed", *pbt)] if pbt is not None else []
    planned += [PlannedMethod(COMMON_XI, "autotune", {"xi": common_xi})] if common_xi is not None else []
    if reevaluated:
        picks = {mode: reevaluated_pick(storage, study_name(definition.env, mode, profile)) for mode in values}
        if not any(picks.values()):
            raise ValueError(f"--reevaluated: neither TPE study of {definition.env} has a finished re-evaluation; run "
                             f"`rig-autotune study --env {definition.env} --profile {profile} --reevaluate K` first")
        planned += [PlannedMethod(REEVALUATED_BEST[mode], mode, pick.params) for mode, pick in picks.items() if pick]
    unknown = [m for m in methods if m not in {p.method for p in planned}]
    if unknown:
        raise ValueError(f"--methods {','.join(unknown)}: the confirmation of {definition.env} here runs "
                         f"{', '.join(p.method for p in planned)}")
    return _prepare_planned(target, storage, definition, "confirm", profile, seeds, heartbeat_s, bf16,
                            [p for p in planned if not methods or p.method in methods])


def prepare_sensitivity(target: StorageTarget, definition: StudyDefinition, profile: str, seeds: int,
                        heartbeat_s: int, bf16: bool = False) -> str:
    """The sensitivity study's name (E5), with every planned run enqueued: for each seed, the paper's selected
    counts of the env (its default counts where the paper selected none) and each limited baseline
    (harness.definition.sensitivity_methods). It needs no other study first."""
    planned = [PlannedMethod(b.name, "fixed", _params(b.counts)) for b in sensitivity_methods(definition)]
    return _prepare_planned(target, target.open(), definition, "sensitivity", profile, seeds, heartbeat_s, bf16,
                            planned)


def _prepare_planned(target: StorageTarget, storage, definition: StudyDefinition, kind: Kind, profile: str,
                     seeds: int, heartbeat_s: int, bf16: bool, planned: list[PlannedMethod]) -> str:
    """Study `<env>-<kind>-<profile>`'s name, created once with its plan: a run of each planned method at each of
    the definition's first `seeds` confirmation seeds (paired across methods)."""
    runs = [{"method": p.method, "mode": p.mode, "seed": seed, "params": p.params, "schedule": p.schedule}
            for seed in definition.confirm_seeds[:seeds] for p in planned]
    plan = StudyPlan.create(definition, kind, None, profile, len(runs), heartbeat_s, bf16=bf16)
    return _plan_runs(target, storage, study_name(definition.env, kind, profile), plan, runs)


def prepare_reevaluate(target: StorageTarget, definition: StudyDefinition, names: list[str], k: int,
                       heartbeat_s: int) -> list[str]:
    """The companion studies of TPE studies `names` (harness.reevaluate), each with its reruns enqueued: its K best
    COMPLETE trials at each of the definition's reevaluate_seeds. A rerun with a larger K, or after the search has
    gained better trials, adds what is missing."""
    storage = target.open()
    companions = []
    for name in names:
        study = load_study(storage, name)
        searched = StudyPlan.from_study(study)
        complete = sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)),
                          key=lambda t: (t.values[0], t.number))
        if k > len(complete):
            raise ValueError(f"--reevaluate {k}: {name} has {len(complete)} COMPLETE trials")
        runs = [{"method": REPEATS[searched.mode], "mode": searched.mode, "seed": seed, "repeats": t.number,
                 "params": t.params, "schedule": None} for t in complete[:k] for seed in definition.reevaluate_seeds]
        # the search's own settings, so that a rerun trains as its trial did but at its own seed's VAE
        plan = dataclasses.replace(searched, kind="reevaluate", budget=len(runs), heartbeat_s=heartbeat_s,
                                   vae_seed=None, pruner="none")
        companions.append(_plan_runs(target, storage, reevaluate_name(name), plan, runs))
    return companions


def _plan_runs(target: StorageTarget, storage, name: str, plan: StudyPlan, runs: list[dict]) -> str:
    """Study `name` (created with `plan` if new) with each of `runs` enqueued that it does not hold yet; a run is its
    method, seed and (a rerun) the trial it repeats, and one held with other parameters is refused. Its budget grows
    to cover every run it holds."""
    def key(attrs: dict) -> tuple:
        return attrs["method"], attrs["seed"], attrs.get("repeats")

    with target.lock().held():
        stored = _stored_plan(storage, name, plan)
        if stored is None:
            study = optuna.create_study(study_name=name, storage=storage, direction="minimize")
            study.set_user_attr(PLAN_ATTR, plan.to_attr())
        else:
            study = load_study(storage, name)
        target.record_artifacts(study)
        present = {key(t.user_attrs): t for t in study.get_trials(deepcopy=False) if _counts_as_planned(t)}
        for run in runs:
            trial = present.get(key(run))
            attrs = {k: v for k, v in run.items() if k != "params" and v is not None}
            if trial is None:
                study.enqueue_trial(run["params"], user_attrs=attrs)
            elif (_planned_params(trial), trial.user_attrs.get("schedule")) != (run["params"], run["schedule"]):
                ran = _described(_planned_params(trial), trial.user_attrs.get("schedule"))
                raise ValueError(f"study {name} already ran {run['method']} with {ran}, but it would now run "
                                 f"{_described(run['params'], run['schedule'])}; use another --db for the new "
                                 f"values")
        budget = len(set(present) | {key(run) for run in runs})
        if stored is not None and stored.budget < budget:  # --seeds, --methods or --reevaluate adds runs
            study.set_user_attr(PLAN_ATTR, dataclasses.replace(stored, budget=budget).to_attr())
            _say_budget(name, stored.budget, budget, "planned runs")
    return name


def _say_budget(name: str, before: int, now: int, what: str) -> None:
    """One line: a rerun with another --trials (or none: the definition's) or more --seeds changed the budget."""
    print(f"{name}: budget {'raised' if now > before else 'lowered'} from {before} to {now} {what} by this rerun",
          file=sys.stderr)


def _stored_plan(storage, name: str, plan: StudyPlan) -> StudyPlan | None:
    """The plan stored with study `name` (None if there is no such study); ValueError if it runs
    something other than `plan` would."""
    if name not in optuna.get_all_study_names(storage):
        return None
    stored = StudyPlan.from_study(load_study(storage, name))
    differences = stored.differences(plan)
    if differences:
        raise ValueError(f"study {name} was created with other settings ({'; '.join(differences)}); "
                         f"restore them or use another --db")
    return stored


def _best_params(storage, name: str, definition: StudyDefinition, profile: str) -> dict:
    if name not in optuna.get_all_study_names(storage):
        raise ValueError(f"no study {name} yet; run `rig-autotune study --env {definition.env} --profile {profile}` first")
    study = load_study(storage, name)
    plan, tally = StudyPlan.from_study(study), Tally.of(study.get_trials(deepcopy=False))
    if tally.done(plan) < plan.budget:
        raise ValueError(f"study {name} has {tally.done(plan)}/{plan.budget} trials done; finish it first "
                         f"(rerun `rig-autotune study --env {definition.env} --profile {profile}`)")
    return study.best_trial.params


def _pbt_best(storage, definition: StudyDefinition, profile: str) -> tuple[dict, list[list[int]]] | None:
    """The PBT study's best member, the one of the lowest objective (as Ray's PBT ranks its members): its
    final counts and its lineage's counts of every epoch, both in the paper's units as fixed params are
    (scaled_counts gives the lineage's back exactly: a count in the profile's units over count_scale <= 1,
    rounded, scales back to itself); None without a PBT study with a COMPLETE member."""
    name = study_name(definition.env, PBT_METHOD, profile)
    if name not in optuna.get_all_study_names(storage):
        return None
    study = load_study(storage, name)
    if not Tally.of(study.get_trials(deepcopy=False)).complete:
        return None
    best, scale = study.best_trial, count_scale(profile)
    series = best.user_attrs["series"]
    schedule = [[round(n / scale) for n in epoch] for epoch in zip(series["n_e"], series["n_b"], series["n_theta"])]
    if len(schedule) != scaled_epochs(definition, profile):
        raise ValueError(f"study {name}'s best member trained {len(schedule)} epochs, the confirmation runs "
                         f"{scaled_epochs(definition, profile)}; rerun PBT or use another --db")
    return best.params, schedule


def _described(params: dict, schedule: list | None) -> str:
    return f"{params}" + (f" and schedule {schedule}" if schedule is not None else "")


def _params(counts: Counts) -> dict:
    return {"N_e": counts.n_e, "N_b": counts.n_b, "N_theta": counts.n_theta}


def _planned_params(trial: optuna.trial.FrozenTrial) -> dict:
    """The parameters a run was planned with: a WAITING trial holds them only as enqueue_trial's fixed_params."""
    return trial.params or trial.system_attrs.get("fixed_params", {})


def _counts_as_planned(trial: optuna.trial.FrozenTrial) -> bool:
    """A run exists while it waits, runs, or has ended; a FAIL without an error was a dead worker's or
    an interrupted trial, whose retry is the run (or, retries spent, it is planned anew)."""
    return trial.state != TrialState.FAIL or "error" in trial.user_attrs
