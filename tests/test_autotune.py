import pytest

from rig.autotune import Counts, autotune_counts, epoch_counts
from rig.config import make_config


def test_rule_values():
    # N_e = N_theta = int(xi * L); N_b = int(xi * L * l)
    assert autotune_counts(1000.0, 0.5, 50, (100, 6000), (100, 300_000)) == Counts(n_e=500, n_b=25_000, n_theta=500)


def test_rule_clips_to_bounds():
    low = autotune_counts(10.0, 0.1, 50, (100, 6000), (100, 300_000))
    assert (low.n_e, low.n_theta, low.n_b) == (100, 100, 100)
    high = autotune_counts(1e6, 2.0, 50, (100, 6000), (100, 300_000))
    assert (high.n_e, high.n_theta, high.n_b) == (6000, 6000, 300_000)


def test_rule_rejects_nan():
    with pytest.raises(ValueError, match="finite"):
        autotune_counts(float("nan"), 1.0, 50, (1, 10), (1, 10))


def test_defaults_before_first_measurement_and_fixed_mode():
    config = make_config("paper", mode="autotune", xi=0.5)
    assert epoch_counts(config, None) == Counts(n_e=3000, n_b=300_000, n_theta=3000)
    assert epoch_counts(config, 2000.0) == Counts(n_e=1000, n_b=50_000, n_theta=1000)
    fixed = make_config("paper", mode="fixed", n_e=123, n_b=4567, n_theta=89)
    assert epoch_counts(fixed, 2000.0) == Counts(n_e=123, n_b=4567, n_theta=89)


@pytest.mark.parametrize("field,value", [("xi", 0.0), ("xi", -1.0), ("n_e", 0), ("n_theta", 0), ("n_b", 0)])
def test_config_rejects_out_of_range(field, value):
    with pytest.raises(ValueError, match=field):
        make_config("smoke", **{field: value})


def test_unknown_profile():
    with pytest.raises(ValueError, match="unknown profile"):
        make_config("huge")
