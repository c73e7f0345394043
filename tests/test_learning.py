"""It learns: on nowall, SAC reaches its goals far better than a uniform random policy, and better than a
policy that ignores the goal and drives to the arena's centre.

One run, in autotune mode at a xi whose counts (N_e = N_theta 526 -> 318 at seed 0) bracket the fixed
mode's 300: the two modes train the same SAC, VAE and relabelling and differ only in where the counts come
from, which tests/test_trainer.py and tests/test_harness.py check exactly for both, so a second run in fixed
mode (~107 CPU-s) would guard nothing more.

The run is quick's SAC and counts for 12 of its 15 epochs, with a lighter VAE (`LIGHT_VAE`): this guards
the learning, not L's faithfulness to the paper. At quick's own VAE (4,300 pretraining steps, 100 fine-tuning
batches an epoch) a run costs twice the CPU, and nowall's final distance came out worse, not better (seeds 0
and 1, 20 eval episodes, mean of the last 3 of 15 epochs: fixed 1.93 and 2.46, autotune 2.25 and 2.66; at the
light VAE 1.44 and 1.30, 1.75 and 1.53), so the margin over the bar (2.31) would be too thin for one seed.
After 12 epochs at the light VAE, seeds 0-2 stood at fixed 1.76, 1.44, 1.35 and (seeds 1, 2) autotune
1.42, 1.12; after 10, at up to 1.87."""

import numpy as np
import pytest

from rig.config import make_config
from rig.envs import make_env
from rig.trainer import train

pytestmark = pytest.mark.slow

LIGHT_VAE = dict(vae_pretrain_epochs=25, vae_batches=30)
"""1,055 pretraining steps on quick's 3,000 goal images, 30 fine-tuning batches an epoch"""
XI = 2.0
"""at the light VAE's L (~2,600 after epoch 0, falling to ~1,500) N_e = xi * L * s runs 526 -> 318, inside
the clips, near the fixed mode's 300; the paper's 0.608 gives too few updates to learn in 15 epochs"""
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


EPOCHS = 12
"""where the last 3 epochs' mean is well past the bar (docstring above); quick runs 15"""


def quick(**values):
    return make_config("quick", env="nowall", vae_seed=0, threads=1, epochs=EPOCHS, eval_episodes=EVAL_EPISODES,
                       **LIGHT_VAE, **values)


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
