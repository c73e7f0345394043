"""`study --reevaluate K`: after a TPE search, its K best trials rerun at a few fresh seeds, and the pick is the trial
of the best mean over its reruns, as SMAC's intensification and irace's racing judge the configurations of a noisy
objective by more than one run (Optuna has neither built in).

The reruns are the planned runs of a companion study, `<study>-reevaluate` in the same storage, which
optuna-dashboard shows beside the search, and not trials of the search: enqueued there, they would be COMPLETE trials
of the search, and TPE's sampler reads every COMPLETE trial as an observation, so a point it had seen would count
again, once per rerun, in its split of good and bad trials, in the search's budget and in its best_trial. A rerun's
user attributes say which trial it repeats (`repeats`, that trial's number), its seed (the definition's
reevaluate_seeds) and its method (definition.REPEATS). It pretrains the VAE of its own seed (its plan's vae_seed is
None; the K trials' reruns at one seed share it), as a confirmation run does, so that the mean estimates what the
confirmation measures. The pick is judged on the reruns alone: a trial's value in the search is the one that
selected it, its luck at that seed included, which is what the reruns leave out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import optuna
from optuna.trial import TrialState

from harness.launch import shown_params
from harness.storage import load_study

SUFFIX = "-reevaluate"


def reevaluate_name(name: str) -> str:
    """The companion study of TPE study `name`, which holds its reruns."""
    return f"{name}{SUFFIX}"


@dataclass(frozen=True)
class Reevaluated:
    """A trial of the search and its reruns."""

    trial: int
    """its number in the TPE study"""
    params: dict
    values: tuple[float, ...]
    """its reruns' objectives, by seed"""

    @property
    def mean(self) -> float:
        return float(np.mean(self.values))


def reevaluated(storage, name: str) -> list[Reevaluated]:
    """The trials of TPE study `name` whose every planned rerun is COMPLETE, the best mean first (of ties, the lower
    trial number); none without a companion study."""
    companion = reevaluate_name(name)
    if companion not in optuna.get_all_study_names(storage):
        return []
    trials = load_study(storage, companion).get_trials(deepcopy=False)
    runs = {(t.user_attrs["repeats"], t.user_attrs["seed"]): t for t in trials if t.state == TrialState.COMPLETE}
    planned: dict[int, set[int]] = {}
    for t in trials:
        planned.setdefault(t.user_attrs["repeats"], set()).add(t.user_attrs["seed"])
    found = [Reevaluated(number, runs[number, min(seeds)].params,
                         tuple(runs[number, s].values[0] for s in sorted(seeds)))
             for number, seeds in planned.items() if all((number, s) in runs for s in seeds)]
    return sorted(found, key=lambda r: (r.mean, r.trial))


def reevaluated_pick(storage, name: str) -> Reevaluated | None:
    """The re-evaluated trial of the best mean, None before any trial's reruns are all COMPLETE."""
    found = reevaluated(storage, name)
    return found[0] if found else None


def summary(storage, name: str) -> str:
    """One line: each re-evaluated trial's value in the search and its mean over the reruns, and the pick."""
    found = reevaluated(storage, name)
    if not found:
        return f"{name}: no trial has all of its reruns COMPLETE"
    search = {t.number: t.values[0] for t in load_study(storage, name).get_trials(deepcopy=False)
              if t.state == TrialState.COMPLETE}
    trials = "; ".join(f"trial {r.trial} {search[r.trial]:.4g} in the search, {r.mean:.4g} over {len(r.values)} seeds"
                       for r in found)
    return (f"{name} re-evaluated: {trials}. The pick: trial {found[0].trial} ({shown_params(found[0].params)}), "
            f"which `rig-autotune confirm --reevaluated` confirms")
