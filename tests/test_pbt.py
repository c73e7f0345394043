"""Population-based training (issue 12) at the smoke profile with a population of 3: every member's
final lineage is recorded as a trial the reports read; a rerun adds nothing. Skipped without the
`pbt` extra (Ray Tune); `make test` installs it."""

import pytest

pytest.importorskip("ray.tune")

from optuna.trial import TrialState
from studyrun import cli, sqlite_url, study_of

from harness.definition import PBT_METHOD, Counts, scaled_counts
from rig.device import cpu_name
from studies import load

NAME = "nowall-pbt-smoke"


def test_a_population_is_trained_and_each_members_lineage_recorded(tmp_path):
    db = tmp_path / "pbt.db"
    common = ("pbt", "--env", "nowall", "--profile", "smoke", "--population", 3, "--concurrent", 2, "--db", db)
    args = (*common, "--interval", 1)
    result = cli(*args, timeout=900)
    assert result.returncode == 0, (result.stdout + result.stderr)[-3000:]
    lines = [line for line in result.stderr.splitlines() if "member-epochs" in line]
    assert lines and lines[-1].startswith(f"{NAME}: 9/9 member-epochs, best now "), result.stderr[-3000:]
    study = study_of(sqlite_url(db), NAME)
    assert study.user_attrs["plan"]["kind"] == "pbt" and study.user_attrs["plan"]["budget"] == 3
    trials = study.get_trials()
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 3
    assert sorted(t.user_attrs["member"] for t in trials) == [0, 1, 2]
    for t in trials:
        series = t.user_attrs["series"]
        assert t.user_attrs["method"] == PBT_METHOD and series["epoch"] == [0, 1, 2]  # a whole run each
        assert t.user_attrs["cpu"] == cpu_name()
        assert sorted(t.intermediate_values) == [0, 1, 2] and "trajectories_artifact" in t.user_attrs
        # The last epoch ran with the counts the member ended with (its params, in the paper's units).
        scaled = scaled_counts(Counts(t.params["N_e"], t.params["N_b"], t.params["N_theta"]), "smoke")
        assert (series["n_e"][-1], series["n_b"][-1], series["n_theta"][-1]) == \
               (scaled["n_e"], scaled["n_b"], scaled["n_theta"])
        assert t.user_attrs["cost"]["env_steps"] == sum(series["n_e"])
        assert t.value == pytest.approx(sum(series["image_distance"]) / 3)  # the TPE trials' objective
    assert not (tmp_path / "pbt.db-artifacts" / "pbt" / NAME).exists()  # Ray's checkpoints are gone
    # One pretraining for the whole population (common random numbers, as in a TPE search)
    assert len(list((tmp_path / "pbt.db-artifacts" / "pretrained").glob("*.pt"))) == 1
    assert {t.user_attrs["config"]["vae_seed"] for t in trials} == {load("nowall").seed}
    again = cli(*args, timeout=300)
    assert again.returncode == 0 and "already holds its population" in again.stdout
    assert len(study_of(sqlite_url(db), NAME).get_trials()) == 3
    changed = cli(*common, "--interval", 2, timeout=300)
    assert changed.returncode == 2 and "other settings" in changed.stderr
