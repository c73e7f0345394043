import math
import subprocess
import sys

import pytest

from rig.calibrate import calibrate, clipped_share
from rig.config import make_config


def test_clipped_share_is_the_log_share_of_the_xi_range_outside_the_clips():
    config = make_config("paper")  # N_e in [100, 6000], s = 1
    # xi * 1000 < 100 for xi < 0.1: nothing of [0.1, 2] below the floor; above 6000 never
    assert clipped_share(1000.0, config, (0.1, 2.0)) == 0.0
    # L = 500: floor up to xi = 0.2, ceiling from xi = 12 (outside)
    assert clipped_share(500.0, config, (0.1, 2.0)) == pytest.approx(math.log(2) / math.log(20))
    # L = 6000: floor below xi = 0.0167, ceiling from xi = 1
    assert clipped_share(6000.0, config, (0.1, 2.0)) == pytest.approx(math.log(2) / math.log(20))
    # the profile's count scale: quick's bounds are a tenth, and so are its counts
    assert clipped_share(500.0, make_config("quick"), (0.1, 2.0)) == pytest.approx(math.log(2) / math.log(20))
    assert clipped_share(1e7, config, (0.1, 2.0)) == 1.0


def test_calibration_applies_the_rule_to_the_runs_own_pretrained_l():
    config = make_config("smoke", mode="autotune")
    result = calibrate(config, (0.1, 2.0))
    assert result.pretrain.neg_elbo > 0 and [row.xi for row in result.rows] == [0.1, 2.0]
    scaled = 0.1 * result.pretrain.neg_elbo * config.count_scale
    assert result.rows[0].counts.n_theta == min(max(int(scaled), config.n_min), config.n_max)


def test_calibrate_command_shows_l_the_counts_and_warns_when_clipped():
    result = subprocess.run([sys.executable, "-m", "rig_autotune", "calibrate", "--env", "nowall", "--profile", "smoke"],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "L = " in result.stdout and "(the paper's xi)" in result.stdout and "0.608" in result.stdout
    # smoke's two pretraining passes leave L ~ 10^5: every xi of the range clips N_e to smoke's ceiling
    assert "100% of xi in [0.1, 2]" in result.stdout and "warning: the clips decide" in result.stderr


def test_calibrate_bad_input_is_one_line():
    result = subprocess.run([sys.executable, "-m", "rig_autotune", "calibrate", "--xi", "-1", "--profile", "smoke"],
                            capture_output=True, text=True)
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1 and "xi" in result.stderr


def _plan(profile):
    from harness.plan import StudyPlan
    from studies import load

    return StudyPlan.create(load("multiwall"), "tpe", "autotune", profile, 40, 30)


def test_a_search_whose_xi_range_the_clips_decide_is_refused_at_a_faithful_profile():
    from harness.prepare import xi_range_line

    # quick: N_e = xi * L / 10 in [10, 600]; L = 3,000 keeps all of xi in [0.1, 2] inside the clips
    assert "N_e sits at a bound for 0% of xi" in xi_range_line(3_000.0, _plan("quick"))
    with pytest.raises(ValueError, match=r"L = 20,776 after pretraining, so N_e sits at a bound for 65% .* --force"):
        xi_range_line(20_776.0, _plan("quick"))  # quick's multiwall L before the VAE trained enough
    assert "100% of xi" in xi_range_line(1e6, _plan("smoke"))  # smoke studies are for tests: said, not refused


def test_a_study_over_xi_says_what_the_rule_makes_of_its_pretrained_l(tmp_path):
    result = subprocess.run([sys.executable, "-m", "rig_autotune", "study", "--env", "nowall", "--profile", "smoke",
                             "--mode", "autotune", "--trials", "1", "--workers", "1", "--db", str(tmp_path / "s.db")],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "nowall at smoke: L = " in result.stderr and "after pretraining, so N_e sits at a bound" in result.stderr
    # said before the silent minutes of pretraining, not after them
    assert 0 <= result.stderr.find("pretraining the VAE that the search over xi shares") < result.stderr.find("L = ")
    # the search's one pretraining, which its trial found in the cache
    assert len(list((tmp_path / "s.db-artifacts" / "pretrained").glob("*.pt"))) == 1
