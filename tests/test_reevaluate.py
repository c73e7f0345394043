"""`study --reevaluate K` (harness.reevaluate): the K best trials of a search rerun at fresh seeds in a companion
study, the pick the best mean over the reruns, and `confirm --reevaluated` confirming it: on a synthetic search whose
best single trial has bad reruns, and end to end on a real smoke search."""

from __future__ import annotations

import optuna
import pytest
from optuna.trial import TrialState

from harness.definition import OPTUNA_BEST, REEVALUATED_BEST, REPEATS
from harness.plan import PLAN_ATTR, study_name
from harness.prepare import prepare_confirm, prepare_reevaluate
from harness.reevaluate import reevaluate_name, reevaluated_pick, summary
from harness.storage import resolve
from studies import load
from studyrun import add_tpe_study, cli, snapshot, sqlite_url, study_of

PROFILE = "smoke"
SEEDS = load("nowall").reevaluate_seeds
XI = study_name("nowall", "autotune", PROFILE)

optuna.logging.set_verbosity(optuna.logging.WARNING)


def test_the_reevaluated_pick_is_the_best_mean_over_the_reruns_not_the_best_single_trial(tmp_path):
    db = tmp_path / "nowall.db"
    url, target = sqlite_url(db), resolve(None, str(db), None, None, must_exist=False)
    # trial 0 is the search's best, by a seed's luck; trial 1 is the next best
    add_tpe_study(url, "nowall", "autotune", PROFILE, [({"xi": 1.8}, 7.0), ({"xi": 0.6}, 8.0), ({"xi": 0.2}, 12.0)])
    add_tpe_study(url, "nowall", "fixed", PROFILE, [({"N_e": 300, "N_b": 30000, "N_theta": 300}, 9.0)])
    search = snapshot(study_of(url, XI))
    [name] = prepare_reevaluate(target, load("nowall"), [XI], 2, 30)
    assert name == reevaluate_name(XI) == f"{XI}-reevaluate" and reevaluated_pick(target.open(), XI) is None
    companion = study_of(url, name)
    plan = companion.user_attrs[PLAN_ATTR]
    assert (plan["kind"], plan["mode"], plan["budget"], plan["vae_seed"]) == ("reevaluate", "autotune", 6, None)
    waiting = companion.get_trials()
    assert [(t.user_attrs["repeats"], t.user_attrs["seed"], t.user_attrs["method"]) for t in waiting] == \
        [(number, seed, REPEATS["autotune"]) for number in (0, 1) for seed in SEEDS]
    assert all(t.state == TrialState.WAITING for t in waiting)
    # the reruns as a worker tells them: trial 0 at 11 on every fresh seed, trial 1 at 9
    for _ in waiting:
        trial = companion.ask()
        xi = trial.suggest_float("xi", 0.1, 2.0, log=True)
        companion.tell(trial, 11.0 if trial.user_attrs["repeats"] == 0 else 9.0 + (trial.user_attrs["seed"] - 2001))
        assert xi == {0: 1.8, 1: 0.6}[trial.user_attrs["repeats"]]
    pick = reevaluated_pick(target.open(), XI)
    assert (pick.trial, pick.params, pick.values, pick.mean) == (1, {"xi": 0.6}, (8.0, 9.0, 10.0), 9.0)
    assert snapshot(study_of(url, XI)) == search  # the reruns never entered the search TPE samples from
    assert "trial 1 8 in the search, 9 over 3 seeds; trial 0 7 in the search, 11 over 3 seeds. The pick: trial 1 " \
           "(xi 0.6)" in summary(target.open(), XI)
    # the confirmation runs the pick beside the single-seed best; the fixed search has no re-evaluation
    confirm = prepare_confirm(target, load("nowall"), PROFILE, 1, 30, reevaluated=True)
    planned = {t.user_attrs["method"]: t.system_attrs["fixed_params"] for t in study_of(url, confirm).get_trials()}
    assert planned[OPTUNA_BEST["autotune"]] == {"xi": 1.8} and planned[REEVALUATED_BEST["autotune"]] == {"xi": 0.6}
    assert REEVALUATED_BEST["fixed"] not in planned
    # a larger K adds the third trial's reruns, and keeps the others
    told = snapshot(study_of(url, name))[1]
    prepare_reevaluate(target, load("nowall"), [XI], 3, 30)
    companion = study_of(url, name)
    assert companion.user_attrs[PLAN_ATTR]["budget"] == 9 and snapshot(companion)[1][:6] == told
    assert [t.user_attrs["repeats"] for t in companion.get_trials(states=(TrialState.WAITING,))] == [2, 2, 2]
    assert reevaluated_pick(target.open(), XI).trial == 1  # trial 2's reruns are not all done: no candidate yet
    with pytest.raises(ValueError, match=f"--reevaluate 4: {XI} has 3 COMPLETE trials"):
        prepare_reevaluate(target, load("nowall"), [XI], 4, 30)


def test_confirm_reevaluated_needs_a_reevaluation(tmp_path):
    db = tmp_path / "nowall.db"
    url, target = sqlite_url(db), resolve(None, str(db), None, None, must_exist=False)
    add_tpe_study(url, "nowall", "autotune", PROFILE, [({"xi": 1.8}, 7.0)])
    add_tpe_study(url, "nowall", "fixed", PROFILE, [({"N_e": 300, "N_b": 30000, "N_theta": 300}, 9.0)])
    with pytest.raises(ValueError, match="neither TPE study of nowall has a finished re-evaluation"):
        prepare_confirm(target, load("nowall"), PROFILE, 1, 30, reevaluated=True)
    assert study_name("nowall", "confirm", PROFILE) not in optuna.get_all_study_names(url)


def test_study_reevaluate_reruns_the_best_trial_at_fresh_seeds_and_a_rerun_adds_nothing(tmp_path):
    db = tmp_path / "nowall.db"
    args = ["study", "--env", "nowall", "--mode", "autotune", "--profile", PROFILE, "--trials", 2, "--reevaluate", 1,
            "--workers", 2, "--db", db]
    result = cli(*args)
    assert result.returncode == 0, result.stderr[-3000:]
    url = sqlite_url(db)
    search = study_of(url, XI)
    assert len(search.get_trials()) == 2  # the budget, reruns apart
    best = search.best_trial
    reruns = study_of(url, reevaluate_name(XI)).get_trials()
    assert sorted(t.user_attrs["seed"] for t in reruns) == list(SEEDS)
    for t in reruns:
        assert t.state == TrialState.COMPLETE and t.params == best.params
        assert t.user_attrs["repeats"] == best.number and t.user_attrs["method"] == REPEATS["autotune"]
        assert t.user_attrs["config"]["seed"] == t.user_attrs["seed"] and t.user_attrs["config"]["vae_seed"] is None
    mean = sum(t.value for t in reruns) / 3
    assert f"{XI} re-evaluated: trial {best.number} {best.value:.4g} in the search, {mean:.4g} over 3 seeds. The " \
           f"pick: trial {best.number}" in result.stderr
    before = [snapshot(study_of(url, name)) for name in (XI, reevaluate_name(XI))]
    again = cli(*args)
    assert again.returncode == 0 and "joined" not in again.stderr, again.stderr[-3000:]
    assert [snapshot(study_of(url, name)) for name in (XI, reevaluate_name(XI))] == before
