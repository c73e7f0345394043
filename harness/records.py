"""What the studies stored, read once into typed records: a study and its plan, its runs with their per-epoch series
and cost, and the env's kind. Everything that reads a DB (the reports, experiments.pruning_cost) reads it here, and
nothing here writes.

Here, in the harness, because the harness and the experiments write what is read back (the attribute names below
are theirs), and both readers sit above it: the reports and the experiments import this module, never each other.
"""

from __future__ import annotations

import dataclasses
import io
from dataclasses import dataclass, field
from datetime import datetime
from functools import cached_property
from pathlib import Path
from typing import Callable, Literal, Mapping, Sequence

import gymnasium as gym
import numpy as np
import optuna
from optuna.artifacts import FileSystemArtifactStore
from optuna.artifacts.exceptions import ArtifactNotFound
from optuna.storages import RDBStorage
from optuna.trial import TrialState

from harness.choices import cost_value
from harness.plan import PLAN_ATTR, StudyPlan
from harness.storage import ARTIFACTS_ATTR, resolve, shown_url
from rig.envs import CURRICULA, ENV_IDS
from rig.video import read_image

ELBO_DIVERSITY_ATTR = "elbo_diversity"
"""the study user attribute that marks an E1 study (experiments.elbo_diversity) and holds its settings"""
ELBO_REGIME_ATTR = "elbo_regime"
"""the study user attribute that marks a regime study (experiments.elbo_regime): {"profile": ...}"""

ROBOT_VARIABLES: dict[str, tuple[float, ...]] = {
    # top-down to grazing round the default camera's lookat: less of the arm's motion in view, step by step
    "camera_elevation": (-90.0, -70.0, -45.0, -20.0),
    # beyond 1.0 the hand's goals leave the default camera's view
    "workspace_scale": (0.25, 0.5, 1.0),
}
"""E1's robot half: the RobotEnv("reach", ...) parameter each study varies, and its values"""

PAPER_ENVS = ("push", "multipush", "nowall", "multiwall")
"""the paper's E2 environments, in its order; other envs with studies follow alphabetically"""

EnvKind = Literal["robot", "navigation"]


def env_kind(env: str) -> EnvKind:
    """robot where every stage of `env` is a registered MuJoCo task (positions: the end effector's, in metres),
    else navigation (the point's)."""
    stages = [name for _, name in CURRICULA.get(env, ((0, env),))]
    robot = all(name in ENV_IDS and gym.spec(ENV_IDS[name]).entry_point.startswith("rig.envs.robot")
                for name in stages)
    return "robot" if robot else "navigation"


def env_order(envs) -> list[str]:
    """`envs` in the paper's order, the others after it alphabetically."""
    return [e for e in PAPER_ENVS if e in envs] + sorted(set(envs) - set(PAPER_ENVS))


@dataclass(frozen=True)
class Stat:
    """A quantity over runs."""

    mean: float
    std: float
    """ddof 1; nan for a single run"""
    values: tuple[float, ...] = ()
    """the runs' values behind the mean, in the order of their row's runs"""

    @classmethod
    def of(cls, values) -> Stat:
        values = np.asarray(values, dtype=float)
        return cls(float(values.mean()), float(sample_std(values)), tuple(values.tolist()))


def sample_std(values: np.ndarray) -> np.ndarray:
    """The std over runs (axis 0), ddof 1; nan for a single run, which has no spread to estimate."""
    return values.std(axis=0, ddof=1) if len(values) > 1 else np.full(values.shape[1:], np.nan)


@dataclass(frozen=True)
class Cost:
    """A run's totals, as the harness (harness.objective) or experiments.elbo_regime recorded them."""

    cpu_s: float
    """CPU seconds of the run's process (a resumed trial's last attempt only)"""
    env_steps: int = 0
    """exploration env steps, warm-up included"""
    grad_updates: int = 0
    """SAC gradient updates"""
    peak_buffer_transitions: float = 0.0
    """the replay buffer's peak occupancy"""
    mean_buffer_transitions: float = 0.0
    """its mean occupancy over the epochs"""
    peak_rss_mb: float = 0.0
    """elbo-regime runs: the process's peak memory"""

    @classmethod
    def from_attr(cls, attr: Mapping) -> Cost | None:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in attr.items() if k in names}) if attr else None

    def objective(self, name: str, profile: str) -> float:
        """The cost objective `name` (harness.choices.OBJECTIVES) of this run at `profile`."""
        return cost_value(name, dataclasses.asdict(self), profile)


@dataclass(frozen=True)
class Run:
    """A trial, with what the harness or an experiment stored on it."""

    study: str
    number: int
    state: TrialState
    values: tuple[float, ...]
    """one per objective of its study, the image distance first (E1: its one value); () unless COMPLETE"""
    params: Mapping
    method: str | None
    """the harness's method (None for E1)"""
    mode: str | None
    """autotune or fixed (None for E1)"""
    seed: int | None
    series: Mapping[str, tuple]
    """a tuple per quantity the trainer (rig.trainer.EpochStats.row) or E1 records, one entry per epoch"""
    cost: Cost | None
    """None for E1 and for an attempt that ended before its cost was recorded"""
    config: Mapping | None
    """the TrainConfig as the run stored it (runs of older code hold other fields), None for E1"""
    pretrain_neg_elbo: float | None
    """L after pretraining, None where not recorded"""
    trajectories_artifact: str | None
    videos: Mapping[int, str]
    """the artifact id of the rollout video of each epoch recorded (rig.video); {} for runs of older code"""
    goal_strips: Mapping[int, str]
    """the artifact id of the goal strip of each epoch recorded"""
    error: bool
    """a FAIL whose objective raised (not retried)"""
    started: datetime | None
    ended: datetime | None
    attrs: Mapping = field(default_factory=dict, repr=False)
    """every user attribute (the fields above are read from it; the rest is an experiment's own)"""

    @property
    def value(self) -> float:
        """The first objective's value: the image distance (E1: its study's one value)."""
        return self.values[0]

    @classmethod
    def of(cls, study: str, trial: optuna.trial.FrozenTrial) -> Run:
        a = trial.user_attrs
        return cls(study=study, number=trial.number, state=trial.state, values=tuple(trial.values or ()),
                   params=trial.params, method=a.get("method"), mode=a.get("mode"), seed=a.get("seed"),
                   series={k: tuple(v) for k, v in a.get("series", {}).items()}, cost=Cost.from_attr(a.get("cost", {})),
                   config=a.get("config"), pretrain_neg_elbo=a.get("pretrain", {}).get("neg_elbo"),
                   trajectories_artifact=a.get("trajectories_artifact"), videos=_by_epoch(a.get("video_artifacts")),
                   goal_strips=_by_epoch(a.get("goal_strip_artifacts")), error="error" in a,
                   started=trial.datetime_start, ended=trial.datetime_complete, attrs=a)


def _by_epoch(ids: Mapping[str, str] | None) -> dict[int, str]:
    return {int(epoch): artifact for epoch, artifact in (ids or {}).items()}


@dataclass(frozen=True)
class StudyRef:
    """One study of one DB; its trials are read at the first use of `runs`, once."""

    name: str
    """the study's name"""
    db: str
    """the DB file as given on the command line, or the storage URL with its password hidden"""
    storage: RDBStorage = field(repr=False, compare=False)
    """the open storage"""
    artifacts: Path = field(repr=False, compare=False)
    """the folder of the study's artifact store: next to a SQLite file where one is, else as stored with the study,
    else next to the DB (it may not exist)"""
    user_attrs: Mapping = field(repr=False, compare=False)
    """the study's user attributes"""

    @cached_property
    def plan(self) -> StudyPlan | None:
        """The harness's plan (TPE, confirm, sensitivity and PBT studies), else None."""
        return StudyPlan.from_attrs(self.user_attrs[PLAN_ATTR]) if PLAN_ATTR in self.user_attrs else None

    @property
    def elbo(self) -> Mapping | None:
        """The settings of an E1 study, else None."""
        return self.user_attrs.get(ELBO_DIVERSITY_ATTR)

    @property
    def regime(self) -> Mapping | None:
        """The settings of an elbo-regime study, else None. Its profile is not the report's: a report at any
        profile reads the paper profile's runs beside its own."""
        return self.user_attrs.get(ELBO_REGIME_ATTR)

    @property
    def profile(self) -> str | None:
        if self.plan is not None:
            return self.plan.profile
        return next((attrs.get("profile") for attrs in (self.elbo, self.regime) if attrs is not None), None)

    @cached_property
    def runs(self) -> tuple[Run, ...]:
        """Every trial, by number."""
        trials = self.storage.get_all_trials(self.storage.get_study_id_from_name(self.name), deepcopy=False)
        return tuple(Run.of(self.name, t) for t in trials)

    @property
    def complete(self) -> tuple[Run, ...]:
        return tuple(r for r in self.runs if r.state == TrialState.COMPLETE)

    @property
    def pruned(self) -> int:
        """PRUNED trials: stopped early by the study's pruner, so in no per-epoch curve or table of COMPLETE runs,
        though its budget counts them."""
        return sum(r.state == TrialState.PRUNED for r in self.runs)

    def artifact(self, artifact_id: str) -> bytes:
        """An artifact's bytes; ValueError if it is not in the store."""
        store = FileSystemArtifactStore(str(self.artifacts))
        try:
            with store.open_reader(artifact_id) as reader:
                return reader.read()
        except ArtifactNotFound:
            raise ValueError(f"artifact {artifact_id} is not in {self.artifacts}") from None

    def trajectories(self, artifact_id: str) -> dict[str, np.ndarray]:
        """The arrays of a run's trajectories.npz (epoch, positions, goal_positions); ValueError if the artifact
        is not in the store."""
        with np.load(io.BytesIO(self.artifact(artifact_id))) as arrays:
            return {key: arrays[key] for key in arrays.files}

    def image(self, artifact_id: str) -> np.ndarray:
        """The RGB pixels of an image artifact (a goal strip); ValueError if it is not in the store."""
        return read_image(self.artifact(artifact_id))


@dataclass(frozen=True)
class Catalog:
    """The studies of the DBs that could be read."""

    studies: tuple[StudyRef, ...]
    """every study, once"""
    problems: tuple[str, ...]
    """DBs that could not be read, and study names found in more than one DB"""
    read: tuple[str, ...] = ()
    """the DBs that could be read"""

    def find(self, name: str) -> StudyRef | None:
        return next((s for s in self.studies if s.name == name), None)

    def select(self, keep: Callable[[StudyRef], bool]) -> tuple[StudyRef, ...]:
        return tuple(s for s in self.studies if keep(s))

    @property
    def profiles(self) -> tuple[str, ...]:
        return tuple(sorted({s.profile for s in self.studies if s.profile}))

    def harness_studies(self, profile: str, kind: str, curricula: bool,
                        multi: bool = False) -> dict[str, list[StudyRef]]:
        """Harness studies of `kind` at `profile` by env, in the paper's order: the static envs, or the curricula;
        single-objective ones, or with `multi` the multi-objective ones."""
        found: dict[str, list[StudyRef]] = {}
        for ref in self.select(lambda s: s.plan is not None and s.plan.kind == kind and s.plan.profile == profile):
            if (ref.plan.env in CURRICULA) == curricula and (len(ref.plan.objectives) > 1) == multi:
                found.setdefault(ref.plan.env, []).append(ref)
        return {env: found[env] for env in env_order(found)}

    def elbo_studies(self, profile: str, part: str) -> tuple[StudyRef, ...]:
        """E1's studies of `part` (classes or robot) at `profile`."""
        return self.select(lambda s: s.elbo is not None and s.elbo["part"] == part and s.elbo["profile"] == profile)


def open_catalog(dbs: Sequence[str], urls: Sequence[str] = ()) -> Catalog:
    """The studies of SQLite files `dbs` and storage URLs `urls`, through the harness's validated storage."""
    studies: list[StudyRef] = []
    problems: list[str] = []
    read: list[str] = []
    for db, url in [(db, None) for db in dbs] + [(None, url) for url in urls]:
        shown = db or shown_url(url)
        try:
            target = resolve(None, db, url, None, must_exist=True)
            storage = target.open()
            summaries = optuna.get_all_study_summaries(storage, include_best_trial=False)
        except ValueError as error:
            problems.append(f"`{shown}` was not read: {error}")
            continue
        read.append(shown)
        for summary in summaries:
            if any(s.name == summary.study_name for s in studies):
                problems.append(f"study `{summary.study_name}` is in more than one DB; `{shown}`'s copy was left out")
                continue
            # a SQLite file moved with its artifacts (results/quick -> results/quick-v1) finds them next to it
            beside = db is not None and target.artifacts.is_dir()
            artifacts = target.artifacts if beside else Path(summary.user_attrs.get(ARTIFACTS_ATTR, target.artifacts))
            studies.append(StudyRef(summary.study_name, shown, storage, artifacts, summary.user_attrs))
    return Catalog(tuple(studies), tuple(problems), tuple(read))
