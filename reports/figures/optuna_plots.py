"""Optuna's own plots of each TPE study (no paper figure): its optimization history and its hyperparameter
importances."""

from __future__ import annotations

import warnings
from pathlib import Path

import optuna
from matplotlib import pyplot as plt
from matplotlib.figure import Figure
from optuna.visualization import matplotlib as optuna_plots

from harness.records import Catalog, StudyRef
from reports.common import DISTANCE_UNITS, MissingData
from reports.markdown import Section, image, or_missing, save

TITLE = "Optuna's history and hyperparameter importances"
IMPORTANCE_TRIALS = 10
"""the fewest COMPLETE trials fANOVA's importances are drawn from: a forest fitted on fewer says little"""


def gather_tpe_studies(catalog: Catalog, profile: str) -> tuple[StudyRef, ...]:
    """The TPE studies whose history and importances Optuna plots, each with a COMPLETE trial."""
    refs = [ref for refs in catalog.harness_studies(profile, "tpe", False).values() for ref in refs]
    refs += [ref for refs in catalog.harness_studies(profile, "tpe", True).values() for ref in refs]
    with_trials = tuple(ref for ref in refs if ref.complete)
    if not with_trials:
        raise MissingData(f"no TPE study with a COMPLETE trial at profile {profile}; "
                          f"run `rig-autotune study --env ENV --profile {profile}`")
    return with_trials


def _optuna_figure(plot, study: optuna.Study, title: str, size: tuple[float, float]):
    # Optuna marks its matplotlib plots experimental, and sets the ggplot style for the whole process: the
    # rc context takes it back, or every figure drawn after this one would be in it.
    with warnings.catch_warnings(), plt.rc_context():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        ax = plot(study)
    for loc in ("left", "center"):  # Optuna's own title sits on the left; one title only
        ax.set_title("", loc=loc)
    ax.set_title(f"{study.study_name}: {title}")
    ax.figure.set_size_inches(*size)
    ax.figure.tight_layout()
    return ax


def draw_history(study: optuna.Study) -> Figure:
    ax = _optuna_figure(optuna_plots.plot_optimization_history, study, "optimization history", (7, 4.2))
    ax.set_ylabel(f"objective: eval image distance, lower is better\n({DISTANCE_UNITS})", fontsize=9)
    ax.xaxis.get_major_locator().set_params(integer=True)
    return ax.figure


def draw_importances(study: optuna.Study) -> Figure:
    return _optuna_figure(optuna_plots.plot_param_importances, study, "hyperparameter importances (fANOVA)",
                          (7, 3.2)).figure


def section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    return or_missing(TITLE, "no paper figure", lambda: [_write(ref, profile, out)
                                                         for ref in gather_tpe_studies(catalog, profile)])


def _write(ref: StudyRef, profile: str, out: Path) -> Section:
    # Optuna's plots take a study, not records
    study = optuna.load_study(study_name=ref.name, storage=ref.storage)
    files = save(draw_history(study), out, f"optuna-history-{ref.name}")
    note = f"- Pruned: {ref.pruned} trials, stopped early by the study's pruner (not drawn)\n" if ref.pruned else ""
    text = f"- Data: `{ref.db}`: `{ref.name}`\n- Profile: `{profile}`\n{note}\n{image(files, ref.name + ' history')}"
    params = {name for run in ref.runs for name in run.params}
    if len(params) < 2:
        text += f"\n\nNo importance plot: the study searches one parameter ({', '.join(params)}), whose " \
                f"importance is 1 by construction."
    elif len(ref.complete) < IMPORTANCE_TRIALS:
        text += f"\n\nNo importance plot: fANOVA's importances are drawn from {IMPORTANCE_TRIALS} COMPLETE trials " \
                f"up, and the study has {len(ref.complete)}."
    else:
        more = save(draw_importances(study), out, f"optuna-importance-{ref.name}")
        files += more
        text += f"\n\n{image(more, ref.name + ' importances')}"
    return Section(f"{TITLE}: {ref.name}", "No paper figure; Optuna's own plots.\n\n" + text, files)
