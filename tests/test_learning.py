"""It learns: the quick profile on nowall reaches goals far better than a uniform random policy."""

import numpy as np
import pytest

from rig.config import make_config
from rig.envs import make_env
from rig.trainer import train

pytestmark = pytest.mark.slow


def final_distance(result, last=3):
    """Mean final goal distance over the eval episodes of the last epochs."""
    return float(np.mean([e.goal_distance for e in result.epochs[-last:]]))


def random_policy_distance(episodes=30, seed=0):
    env = make_env("nowall")
    env.reset(seed=seed)
    env.action_space.seed(seed)
    finals = []
    for _ in range(episodes):
        env.reset()
        truncated = False
        while not truncated:
            _, _, _, truncated, info = env.step(env.action_space.sample())
        finals.append(info["goal_distance"])
    return float(np.mean(finals))


@pytest.fixture(scope="module")
def random_distance():
    return random_policy_distance()


def test_fixed_mode_learns_on_nowall(random_distance):
    # The quick profile's counts (N_e = N_theta = 300, N_b = 30,000), two seeds.
    distances = [final_distance(train(make_config("quick", env="nowall", mode="fixed", seed=s, threads=1)))
                 for s in (0, 1)]
    assert np.mean(distances) <= 0.5 * random_distance, (distances, random_distance)


def test_autotune_mode_learns_and_follows_the_elbo(random_distance):
    config = make_config("quick", env="nowall", mode="autotune", xi=2.0, seed=0, threads=1)
    result = train(config)
    epochs = result.epochs
    for previous, current in zip(epochs, epochs[1:]):
        assert current.n_e == current.n_theta == min(max(int(2.0 * previous.neg_elbo), config.n_min), config.n_max)
        assert current.n_b == min(max(int(2.0 * previous.neg_elbo * 50), config.n_b_min), config.n_b_max)
    # the -ELBO falls as the VAE learns, and the counts fall with it
    assert epochs[-1].neg_elbo < epochs[0].neg_elbo and epochs[-1].n_e < epochs[1].n_e
    assert final_distance(result) < 0.75 * random_distance, (final_distance(result), random_distance)
