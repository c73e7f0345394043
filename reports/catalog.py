"""The study DBs a report reads: the studies in them, and the COMPLETE runs of a study (PRUNED ones are counted).

Nothing here writes: a DB (a SQLite file or any storage URL) is opened through the harness's validated
storage (harness.storage.resolve), and a study's artifact store is read where the study says it lies.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np
import optuna
from optuna.artifacts import FileSystemArtifactStore
from optuna.artifacts.exceptions import ArtifactNotFound
from optuna.storages import RDBStorage
from optuna.trial import TrialState

from experiments.attrs import ELBO_DIVERSITY_ATTR as ELBO_ATTR
from experiments.attrs import ELBO_REGIME_ATTR as REGIME_ATTR
from harness.plan import PLAN_ATTR
from harness.storage import ARTIFACTS_ATTR, resolve, shown_url


@dataclass(frozen=True)
class StudyRef:
    """One study of one DB."""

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

    @property
    def plan(self) -> Mapping | None:
        """The harness's plan (TPE and confirm studies), else None."""
        return self.user_attrs.get(PLAN_ATTR)

    @property
    def elbo(self) -> Mapping | None:
        """The settings of an E1 study, else None."""
        return self.user_attrs.get(ELBO_ATTR)

    @property
    def regime(self) -> Mapping | None:
        """The settings of an elbo-regime study, else None. Its profile is not the report's: a report at any
        profile reads the paper profile's runs beside its own."""
        return self.user_attrs.get(REGIME_ATTR)

    @property
    def profile(self) -> str | None:
        for attrs in (self.plan, self.elbo, self.regime):
            if attrs is not None:
                return attrs.get("profile")
        return None


@dataclass(frozen=True)
class Run:
    """A COMPLETE trial, with what the harness or E1 stored on it."""

    study: str
    number: int
    values: tuple[float, ...]
    """the trial's values, one per objective of its study (the image distance first)"""
    params: Mapping
    method: str | None
    """the harness's method user attribute (None for E1)"""
    seed: int | None
    series: Mapping[str, list]
    """a list per recorded quantity, one entry per epoch"""
    cost: Mapping
    """the harness's totals (empty for E1)"""
    trajectories_artifact: str | None
    attrs: Mapping = field(default_factory=dict, repr=False)
    """every user attribute of the trial (config, pretrain, ...; the fields above are read from it)"""

    @property
    def value(self) -> float:
        """The first objective's value: the image distance (E1: its study's one value)."""
        return self.values[0]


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


def open_catalog(dbs: Sequence[str], urls: Sequence[str] = ()) -> Catalog:
    """The studies of SQLite files `dbs` and storage URLs `urls`."""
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


def complete_runs(ref: StudyRef) -> tuple[Run, ...]:
    trials = ref.storage.get_all_trials(ref.storage.get_study_id_from_name(ref.name), deepcopy=False,
                                        states=(TrialState.COMPLETE,))
    return tuple(Run(study=ref.name, number=t.number, values=tuple(t.values), params=t.params,
                     method=t.user_attrs.get("method"), seed=t.user_attrs.get("seed"),
                     series=t.user_attrs.get("series", {}), cost=t.user_attrs.get("cost", {}),
                     trajectories_artifact=t.user_attrs.get("trajectories_artifact"), attrs=t.user_attrs)
                 for t in trials)


def pruned_count(ref: StudyRef) -> int:
    """The study's PRUNED trials: stopped early by its pruner (harness.plan), so in no per-epoch curve or
    table of COMPLETE runs, though its budget counts them."""
    return len(ref.storage.get_all_trials(ref.storage.get_study_id_from_name(ref.name), deepcopy=False,
                                          states=(TrialState.PRUNED,)))


def load_trajectories(ref: StudyRef, artifact_id: str) -> dict[str, np.ndarray]:
    """The arrays of a run's trajectories.npz (epoch, positions, goal_positions); ValueError if the
    artifact is not in the store."""
    store = FileSystemArtifactStore(str(ref.artifacts))
    try:
        with store.open_reader(artifact_id) as reader:
            data = reader.read()
    except ArtifactNotFound:
        raise ValueError(f"artifact {artifact_id} is not in {ref.artifacts}") from None
    with np.load(io.BytesIO(data)) as arrays:
        return {key: arrays[key] for key in arrays.files}
