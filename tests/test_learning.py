"""It learns: on nowall, SAC reaches its goals far better than a uniform random policy, and better than a
policy that ignores the goal and drives to the arena's centre.

One run at quick's own settings (its VAE, counts, networks and 50 epochs), with 20 eval episodes an epoch
instead of 5 so that the last 3 epochs' mean is over 60 goals, in autotune mode at xi 2.5, whose counts (N_e
150 -> ~100 at seed 0 as L falls from ~1,100 to ~800) lie inside the clips (5, 300) and near the fixed mode's
150. The two modes train the same SAC, VAE and relabelling and differ only in where the counts come from,
which tests/test_trainer.py and tests/test_harness.py check exactly for both, so a second run in fixed mode
would guard nothing more. At the paper's 0.608 nowall gets ~30 updates an epoch, too few for quick's smaller
networks and batch to learn in 50 epochs (docs/method.md#profiles).

Measured (seed 0, VAE seed 0, mean final goal distance over the last 3 of 50 epochs): autotune at xi 2.5
1.88; the default fixed counts 1.92; a random policy 4.15, so the bar (half of it) is 2.07."""

import numpy as np
import pytest

from rig.config import make_config
from rig.envs import make_env
from rig.trainer import train

pytestmark = pytest.mark.slow

XI = 2.5
"""at quick's L (~1,100 after pretraining on nowall, falling to ~800) N_e = xi * L * s runs 150 -> ~100, inside
the clips, near the fixed mode's 150"""
EVAL_EPISODES = 20
"""eval episodes an epoch (quick: 5): the last 3 epochs' mean is then over 60 goals, so one seed tells learning
from luck"""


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


def quick(**values):
    return make_config("quick", env="nowall", vae_seed=0, threads=1, eval_episodes=EVAL_EPISODES, **values)


@pytest.fixture(scope="module")
def baselines():
    """The bars: half of a random policy's distance, and all of the go-to-centre policy's (~0.7x random)."""
    random = baseline_distance(lambda env, info: env.action_space.sample())
    centre = baseline_distance(lambda env, info: np.clip(-np.asarray(info["position"], np.float32), -1, 1))
    assert centre < 0.8 * random  # the centre is a strong goal-blind answer in a uniform arena
    return min(0.5 * random, centre)


def test_autotune_mode_learns_and_follows_the_elbo(baselines):
    config = quick(mode="autotune", xi=XI, seed=0)
    epochs = train(config).epochs
    for previous, current in zip(epochs, epochs[1:]):
        scaled = XI * previous.neg_elbo * config.count_scale
        assert current.n_theta == min(max(int(scaled), config.n_min), config.n_max)
    # in the reference's units xi lands inside the clips for most epochs
    inside = [config.n_min < e.n_e < config.n_max for e in epochs[1:]]
    assert sum(inside) >= 0.75 * len(inside), [e.n_e for e in epochs]
    # the -ELBO falls as the VAE learns, and the counts fall with it
    assert epochs[-1].neg_elbo < epochs[0].neg_elbo and epochs[-1].n_e < epochs[1].n_e
    distance = final_distance(epochs)
    assert distance < baselines, (distance, baselines)
