"""It learns: at the quick profile on nowall, both modes reach their goals far better than a uniform random
policy, and better than a policy that ignores the goal and drives to the arena's centre."""

import numpy as np
import pytest

from rig.config import make_config
from rig.envs import make_env
from rig.pretrain_cache import PretrainCache
from rig.trainer import train

pytestmark = pytest.mark.slow

XI = 2.0
"""the top of the search range: at quick's 15 epochs the paper's 0.608 gives nowall ~60 updates an epoch (N =
xi * L * s with L ~1,000), too few to learn in so short a run; 2.0 gives ~200, near the fixed mode's 300"""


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
def cache(tmp_path_factory):
    """One pretrained VAE for every run here, as a search's trials share one (vae_seed)."""
    return PretrainCache(tmp_path_factory.mktemp("pretrained"))


def quick(**values):
    return make_config("quick", env="nowall", vae_seed=0, threads=1, **values)


@pytest.fixture(scope="module")
def baselines():
    """The bars: half of a random policy's distance, and all of the go-to-centre policy's (~0.7x random)."""
    random = baseline_distance(lambda env, info: env.action_space.sample())
    centre = baseline_distance(lambda env, info: np.clip(-np.asarray(info["position"], np.float32), -1, 1))
    assert centre < 0.8 * random  # the centre is a strong goal-blind answer in a uniform arena
    return min(0.5 * random, centre)


def test_fixed_mode_learns_on_nowall(baselines, cache):
    # The quick profile's counts (N_e = N_theta = 300, N_b = 30,000), two seeds.
    distances = [final_distance(train(quick(mode="fixed", seed=s), pretrain_cache=cache).epochs) for s in (0, 1)]
    assert np.mean(distances) < baselines, (distances, baselines)


def test_autotune_mode_learns_and_follows_the_elbo(baselines, cache):
    distances = []
    for seed in (0, 1):
        config = quick(mode="autotune", xi=XI, seed=seed)
        epochs = train(config, pretrain_cache=cache).epochs
        for previous, current in zip(epochs, epochs[1:]):
            scaled = XI * previous.neg_elbo * config.count_scale
            assert current.n_theta == min(max(int(scaled), config.n_min), config.n_max)
        # in the reference's units xi lands inside the clips for most epochs
        inside = [config.n_min < e.n_e < config.n_max for e in epochs[1:]]
        assert sum(inside) >= 0.75 * len(inside), [e.n_e for e in epochs]
        # the -ELBO falls as the VAE learns, and the counts fall with it
        assert epochs[-1].neg_elbo < epochs[0].neg_elbo and epochs[-1].n_e < epochs[1].n_e
        distances.append(final_distance(epochs))
    assert np.mean(distances) < baselines, (distances, baselines)
