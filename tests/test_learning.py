"""It learns: at the quick profile on nowall, both modes reach their goals far better than a uniform random
policy, and better than a policy that ignores the goal and drives to the arena's centre."""

import numpy as np
import pytest

from rig.config import make_config
from rig.envs import make_env
from rig.trainer import train

pytestmark = pytest.mark.slow

PAPER_XI_NOWALL = 0.608
"""the paper's Optuna-best xi on nowall"""


def final_distance(epochs, last=3):
    """Mean final goal distance over the eval episodes of the last epochs."""
    return float(np.mean([e.goal_distance for e in epochs[-last:]]))


def baseline_distance(policy, episodes=50, seed=0):
    """Mean final goal distance of a goal-blind policy(env, info) on nowall."""
    env = make_env("nowall")
    env.reset(seed=seed)
    env.action_space.seed(seed)
    finals = []
    for _ in range(episodes):
        _, info = env.reset()
        truncated = False
        while not truncated:
            _, _, _, truncated, info = env.step(policy(env, info))
        finals.append(info["goal_distance"])
    return float(np.mean(finals))


@pytest.fixture(scope="module")
def baselines():
    """The bars: half of a random policy's distance, and all of the go-to-centre policy's (~0.7x random)."""
    random = baseline_distance(lambda env, info: env.action_space.sample())
    centre = baseline_distance(lambda env, info: np.clip(-np.asarray(info["position"], np.float32), -1, 1))
    assert centre < 0.8 * random  # the centre is a strong goal-blind answer in a uniform arena
    return min(0.5 * random, centre)


def test_fixed_mode_learns_on_nowall(baselines):
    # The quick profile's counts (N_e = N_theta = 300, N_b = 30,000), two seeds.
    distances = [final_distance(train(make_config("quick", env="nowall", mode="fixed", seed=s, threads=1)).epochs)
                 for s in (0, 1)]
    assert np.mean(distances) < baselines, (distances, baselines)


def test_autotune_mode_learns_at_the_papers_xi_and_follows_the_elbo(baselines):
    distances = []
    for seed in (0, 1):
        config = make_config("quick", env="nowall", mode="autotune", xi=PAPER_XI_NOWALL, seed=seed, threads=1)
        epochs = train(config).epochs
        for previous, current in zip(epochs, epochs[1:]):
            scaled = PAPER_XI_NOWALL * previous.neg_elbo * config.count_scale
            assert current.n_theta == min(max(int(scaled), config.n_min), config.n_max)
        # in the reference's units the paper's xi lands inside the clips for most epochs (the first, from a
        # VAE fresh out of quick's short pretraining, may reach the ceiling)
        inside = [config.n_min < e.n_e < config.n_max for e in epochs[1:]]
        assert sum(inside) >= 0.75 * len(inside), [e.n_e for e in epochs]
        # the -ELBO falls as the VAE learns, and the counts fall with it
        assert epochs[-1].neg_elbo < epochs[0].neg_elbo and epochs[-1].n_e < epochs[1].n_e
        distances.append(final_distance(epochs))
    assert np.mean(distances) < baselines, (distances, baselines)
