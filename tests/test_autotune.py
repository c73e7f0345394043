import dataclasses
import json

import pytest

from rig.autotune import EpochCounts, autotune_counts, epoch_counts
from rig.config import TrainConfig, make_config


def test_rule_values():
    # as the reference code: N_theta = int(xi * L), N_e = 1 + int(xi * L), N_b = int(l * xi * L)
    assert autotune_counts(1000.0, 0.5, 50, (100, 6000), (100, 300_000)) == EpochCounts(n_e=501, n_b=25_000, n_theta=500)


def test_count_scale_makes_one_xi_mean_the_same_at_every_profile():
    """At a count scale of 0.1 (quick-v2) the paper's xi gives a tenth of the paper's counts from the same L."""
    paper = autotune_counts(1500.0, 0.608, 50, (100, 6000), (100, 300_000))
    quick = autotune_counts(1500.0, 0.608, 50, (10, 600), (10, 30_000), count_scale=0.1)
    assert (paper.n_e, paper.n_theta, paper.n_b) == (913, 912, 45_600)
    assert (quick.n_theta, quick.n_b) == (91, 4560) and quick.n_e == 92


def test_lower_clip_leaves_n_b_below_l_times_n_e_as_the_reference():
    # xi * L = 50: N_e is clipped up to 100 but N_b stays 50 * 50 = 2500 (< l * N_e = 5000)
    assert autotune_counts(100.0, 0.5, 50, (100, 6000), (100, 300_000)) == EpochCounts(n_e=100, n_b=2500, n_theta=100)


def test_quick_profile_scales_every_count_of_the_paper_by_its_count_scale():
    paper, quick = make_config("paper"), make_config("quick")
    assert quick.count_scale == 0.05 and quick.epochs == paper.epochs
    for name in ("n_e", "n_b", "n_theta", "n_min", "n_max", "n_b_min", "n_b_max", "warmup_steps", "vae_batches"):
        assert getattr(quick, name) == round(getattr(paper, name) * quick.count_scale), name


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
    assert epoch_counts(config, 0, None) == EpochCounts(n_e=3000, n_b=300_000, n_theta=3000)
    assert epoch_counts(config, 1, 2000.0) == EpochCounts(n_e=1001, n_b=50_000, n_theta=1000)
    quick = make_config("quick", mode="autotune", xi=0.5)
    assert epoch_counts(quick, 1, 2000.0) == EpochCounts(n_e=51, n_b=2500, n_theta=50)
    fixed = make_config("paper", mode="fixed", n_e=123, n_b=4567, n_theta=89)
    assert epoch_counts(fixed, 1, 2000.0) == EpochCounts(n_e=123, n_b=4567, n_theta=89)


@pytest.mark.parametrize("field,value", [("xi", 0.0), ("xi", -1.0), ("n_e", 0), ("n_theta", 0), ("n_b", 0),
                                         ("count_scale", 0.0), ("elbo_convention", "per-pixel")])
def test_config_rejects_out_of_range(field, value):
    with pytest.raises(ValueError, match=field):
        make_config("smoke", **{field: value})


def test_unknown_profile():
    with pytest.raises(ValueError, match="unknown profile"):
        make_config("huge")


def test_a_schedule_sets_every_epochs_counts_and_survives_the_trials_json():
    schedule = ((10, 100, 20), (20, 50, 10), (50, 200, 5))
    config = make_config("smoke", mode="fixed", schedule=schedule)
    assert [epoch_counts(config, epoch, 2000.0) for epoch in range(3)] == [EpochCounts(*counts) for counts in schedule]
    # The `config` user attribute comes back from the storage as JSON, lists for tuples.
    assert TrainConfig.from_dict(json.loads(json.dumps(dataclasses.asdict(config)))) == config


@pytest.mark.parametrize("overrides,message", [
    (dict(mode="autotune"), "fixed mode only"),
    (dict(schedule=((10, 100, 20),) * 2), "one .* per epoch, 2 for 3"),
    (dict(schedule=((10, 100, 20), (0, 100, 20), (10, 100, 20))), r"epoch 1 has \(0, 100, 20\)"),
    (dict(schedule=((10, 100, 20), (10, 100, 20), (10, 49, 20))), r"epoch 2 has .* one episode of 50 steps"),
])
def test_config_rejects_a_schedule_that_does_not_fit(overrides, message):
    with pytest.raises(ValueError, match=message):
        make_config("smoke", **{"mode": "fixed", "schedule": ((10, 100, 20),) * 3, **overrides})
