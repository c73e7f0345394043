"""A study's plan: what every worker of the study runs, stored with the study itself.

The plan is the study's user attribute `plan`, written once when the study is created. A worker reads
it from the storage, so a worker on another machine needs the code and the storage URL, nothing else,
and cannot run a different search space by accident.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import optuna
from optuna.trial import TrialState

from harness.choices import Pruner
from harness.definition import Mode, StudyDefinition, scaled_epochs
from rig.envs import file_stem

Kind = Literal["tpe", "confirm", "sensitivity", "pbt", "reevaluate"]

PLAN_ATTR = "plan"


DISTANCE_ONLY: tuple[str, ...] = ("distance",)
"""a single-objective study's objectives, and those of every plan stored before multi-objective studies"""


@dataclass(frozen=True)
class StudyPlan:
    """The resolved settings of one study; every field is stored with it."""

    kind: Kind
    """tpe: TPE samples new trials up to the budget; confirm and sensitivity (E5): only the planned (enqueued) runs;
    pbt: a population's members, recorded by harness.pbt when it ends (no worker runs them); reevaluate: the
    planned reruns of a TPE study's best trials (harness.reevaluate)"""
    env: str
    """short env name"""
    profile: str
    """the profile of every trial's config"""
    mode: Mode | None
    """tpe: the mode searched; confirm, sensitivity: None (each planned run carries its mode); pbt: fixed;
    reevaluate: its TPE study's"""
    budget: int
    """tpe: COMPLETE trials wanted; confirm, sensitivity and reevaluate: the number of planned runs; pbt: the
    population"""
    seed: int
    """TPE trial k trains with seed + k; the j-th worker to join seeds its sampler with seed + j"""
    epochs: int
    """training epochs of every trial (already scaled by the profile)"""
    objective_epochs: int
    """the objective is the mean eval image distance over this many last epochs"""
    n_e: tuple[int, int]
    """search range of N_e, paper units"""
    n_b: tuple[int, int]
    """search range of N_b, paper units"""
    n_theta: tuple[int, int]
    """search range of N_theta, paper units"""
    xi: tuple[float, float]
    """search range of xi"""
    heartbeat_s: int
    """seconds between a running trial's heartbeats; a trial silent for 3x as long is failed and retried"""
    objectives: tuple[str, ...] = DISTANCE_ONLY
    """what the trials minimise (harness.choices.OBJECTIVES), the image distance first; more than one:
    a multi-objective study, whose best trials are a Pareto front"""
    vae_seed: int | None = None
    """tpe and pbt: every trial's (member's) VAE pretrains with this seed, one pretraining for the whole
    search (common random numbers: trials differ by their parameters and run seed, not by their VAE); None:
    each run's own seed (confirmation, sensitivity and re-evaluation runs, which pretrain per seed)"""
    bf16: bool = False
    """every trial runs the SAC's and the VAE's hidden layers in bfloat16 (rig.precision), so every worker's
    device must compute it natively"""
    pruner: Pruner = "none"
    """which pruner may stop a TPE trial after an epoch, on its image distance (settings: optuna_pruner); none in
    confirmation, PBT and multi-objective studies (which keep no intermediate values)"""

    @classmethod
    def create(cls, definition: StudyDefinition, kind: Kind, mode: Mode | None, profile: str, budget: int,
               heartbeat_s: int, objectives: tuple[str, ...] = DISTANCE_ONLY, bf16: bool = False,
               pruner: Pruner = "none") -> StudyPlan:
        return cls(kind=kind, env=definition.env, profile=profile, mode=mode, budget=budget, seed=definition.seed,
                   epochs=scaled_epochs(definition, profile), objective_epochs=definition.objective_epochs,
                   n_e=definition.n_e, n_b=definition.n_b, n_theta=definition.n_theta, xi=definition.xi,
                   heartbeat_s=heartbeat_s, objectives=objectives, bf16=bf16, pruner=pruner,
                   vae_seed=definition.seed if kind in ("tpe", "pbt") else None)

    def optuna_pruner(self) -> optuna.pruners.BasePruner:
        """The pruner of the plan, on each epoch's eval image distance (step: the epoch, from 0).

        median: rl-baselines3-zoo's settings for its default pruner. No trial is pruned before 10 are COMPLETE
        (TPE's random start-up trials, so the median is the search space's, not of TPE's own picks), nor before
        a third of the epochs (epoch 16 of quick's 50): the first epochs say little of where a run ends, which
        the objective (the mean of the last 3 epochs) measures. After that a trial stops once its best epoch so
        far is worse than the median of the COMPLETE trials' distances at the same epoch; the best epoch, not
        the last, as one epoch's distance (5 eval episodes at quick) is noisy.

        hyperband: resources are epochs, max_resource the plan's epochs, min_resource a fifth of them (10 of
        quick's 50), reduction factor 3 (Optuna's default). At quick that is two brackets: one compares trials at
        epochs 10 and 30, the other at epoch 30 only, each keeping the best third."""
        if self.pruner == "median":
            return optuna.pruners.MedianPruner(n_startup_trials=10, n_warmup_steps=self.epochs // 3)
        if self.pruner == "hyperband":
            return optuna.pruners.HyperbandPruner(min_resource=max(1, self.epochs // 5), max_resource=self.epochs)
        return optuna.pruners.NopPruner()

    @property
    def grace_period_s(self) -> int:
        return 3 * self.heartbeat_s

    def to_attr(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_study(cls, study: optuna.Study) -> StudyPlan:
        if PLAN_ATTR not in study.user_attrs:
            raise ValueError(f"study {study.study_name} was not created by rig-autotune (it has no plan)")
        return cls.from_attrs(study.user_attrs[PLAN_ATTR])

    @classmethod
    def from_attrs(cls, attr: dict) -> StudyPlan:
        """The plan as `to_attr` stored it. A plan stored before a field existed gets the value every study had
        then: objectives the distance alone, vae_seed None, bf16 False (float32), pruner none."""
        values = dict(attr)
        values.setdefault("objectives", DISTANCE_ONLY)
        values.setdefault("bf16", False)
        values.setdefault("vae_seed", None)
        values.setdefault("pruner", "none")
        for name in ("n_e", "n_b", "n_theta", "xi", "objectives"):  # the storage gives JSON lists back
            values[name] = tuple(values[name])
        return cls(**values)

    def differences(self, other: StudyPlan) -> list[str]:
        """The fields other than the budget and the heartbeat in which `other` differs."""
        return [f"{f.name}: stored {getattr(self, f.name)}, now {getattr(other, f.name)}"
                for f in dataclasses.fields(self) if f.name not in ("budget", "heartbeat_s")
                and getattr(self, f.name) != getattr(other, f.name)]


def study_name(env: str, mode_or_confirm: str, profile: str, objectives: tuple[str, ...] = DISTANCE_ONLY) -> str:
    """`<env>-fixed-<profile>`, `<env>-autotune-<profile>`, `<env>-confirm-<profile>`, `<env>-sensitivity-<profile>` and
    `<env>-pbt-<profile>`; a multi-objective
    study `<env>-<mode>-mo-<cost>-<profile>` (e.g. nowall-fixed-mo-cost-quick), so that it never shares a
    name, and so a DB entry, with the single-objective study of the same space. A user's env `module:ns/Id` as
    `module-ns-Id` (rig.envs.file_stem): the names make folders and files (checkpoints, figures)."""
    costs = f"mo-{'-'.join(objectives[1:])}-" if len(objectives) > 1 else ""
    return f"{file_stem(env)}-{mode_or_confirm}-{costs}{profile}"


@dataclass(frozen=True)
class Tally:
    """A study's trials by state; `finished` and `has_room` apply the plan's budget rule.

    A TPE study's budget counts its COMPLETE and its PRUNED trials, as `study.optimize(n_trials=...)`
    counts every trial it ran: a pruned trial was sampled, trained and judged, and TPE learns from it. So a
    pruned study of 40 trials tries as many points as an unpruned one, at less cost."""

    complete: int
    """COMPLETE trials"""
    pruned: int
    """PRUNED trials: stopped after an epoch by the plan's pruner (only TPE studies have one)"""
    running: int
    """RUNNING trials (a dead worker's included until the heartbeat fails them)"""
    waiting: int
    """WAITING trials: planned runs and retries"""
    errors: int
    """FAIL trials whose objective raised (NaN, out of memory); not retried"""
    failed: int
    """all FAIL trials (stale heartbeats and interrupts too)"""
    best: float | None
    """the best COMPLETE value of the first objective (the image distance)"""

    @classmethod
    def of(cls, trials: list[optuna.trial.FrozenTrial]) -> Tally:
        def count(state):
            return sum(t.state == state for t in trials)

        values = [t.values[0] for t in trials if t.state == TrialState.COMPLETE]
        return cls(complete=count(TrialState.COMPLETE), pruned=count(TrialState.PRUNED),
                   running=count(TrialState.RUNNING), waiting=count(TrialState.WAITING),
                   failed=count(TrialState.FAIL),
                   errors=sum(t.state == TrialState.FAIL and "error" in t.user_attrs for t in trials),
                   best=min(values) if values else None)

    def done(self, plan: StudyPlan) -> int:
        """Trials that count towards the budget."""
        return self.complete + self.pruned if plan.kind == "tpe" else self.complete + self.errors

    def has_room(self, plan: StudyPlan) -> bool:
        if plan.kind != "tpe":  # planned runs only; a PBT study has none, so a worker that joins it ends
            return self.waiting > 0
        # Every trial failing by an exception means the settings are broken; stop rather than loop.
        return self.done(plan) + self.running < plan.budget and self.errors < plan.budget

    def left(self, plan: StudyPlan) -> int:
        """The most trials still to run: a TPE study's budget less those done, or a planned study's WAITING and
        RUNNING runs (a RUNNING trial may be a dead worker's, to be failed and retried)."""
        if plan.kind != "tpe":
            return self.waiting + self.running
        return max(0, plan.budget - self.done(plan))

    def finished(self, plan: StudyPlan) -> bool:
        if plan.kind != "tpe":
            return self.waiting == 0 and self.running == 0
        return self.done(plan) >= plan.budget or self.errors >= plan.budget
