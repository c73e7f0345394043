"""E4's curricula run as confirmation studies of given values, with no TPE study before them."""

import subprocess
import sys

import optuna
import pytest

from harness.definition import GIVEN
from studies import load


@pytest.mark.parametrize("env", ["nav-curriculum", "robot-curriculum"])
def test_curriculum_definitions_load(env):
    definition = load(env)
    assert definition.env == env and definition.given is not None and definition.baselines == ()


def test_confirm_a_curriculum_from_scratch(tmp_path):
    db = tmp_path / "curricula.db"
    result = subprocess.run([sys.executable, "-m", "rig_autotune", "confirm", "--env", "nav-curriculum", "--profile", "smoke",
                             "--seeds", "1", "--workers", "2", "--db", str(db)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-2000:]
    study = optuna.load_study(study_name="nav-curriculum-confirm-smoke", storage=f"sqlite:///{db}")
    trials = study.get_trials()
    assert sorted(t.user_attrs["method"] for t in trials) == sorted(GIVEN.values())
    assert all(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
    by_method = {t.user_attrs["method"]: t for t in trials}
    assert by_method[GIVEN["autotune"]].params == {"xi": 0.608}
    # 150 paper epochs at smoke's epoch scale 0.06: 9 epochs, switching at 3 and 6
    envs = by_method[GIVEN["fixed"]].user_attrs["series"]["env"]
    assert envs == ["nowall"] * 3 + ["multiwall"] * 3 + ["multicolor"] * 3
    assert set(by_method[GIVEN["fixed"]].user_attrs["series"]["n_e"]) == {50}  # 3000 at smoke's 1/60
