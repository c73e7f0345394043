"""A finished run's policy replayed (`rig-autotune enjoy`): its networks (rig.checkpoint.RunWeights) loaded, episodes
rolled out on its env or another with the same actions (transfer), each recorded."""

from __future__ import annotations

import dataclasses

import numpy as np

from rig.checkpoint import RunWeights
from rig.config import TrainConfig
from rig.envs import env_schedule, make_env
from rig.trainer import Evaluation, evaluate, new_sac
from rig.vae import ConvVAE


def run_env(weights: RunWeights) -> str:
    """The env a run ended in: its own, or its curriculum's last stage."""
    config = TrainConfig.from_dict(weights.config)
    return env_schedule(config.env, config.curriculum_scale)[-1][1]


def replay(weights: RunWeights, env: str, episodes: int, seed: int) -> Evaluation:
    """`episodes` deterministic episodes of the run's policy on `env`, on the CPU, the env seeded with `seed`, every
    episode recorded; ValueError with one line where the env's actions are not the policy's."""
    config = dataclasses.replace(TrainConfig.from_dict(weights.config), device="cpu")
    eval_env = make_env(env, config.max_path_length)
    try:
        eval_env.reset(seed=seed)
        vae = ConvVAE(config.latent_dim, config.vae_bf16, config.vae_fast)
        vae.load_state_dict(weights.vae)
        sac = new_sac(config, int(np.prod(eval_env.action_space.shape)))
        try:
            sac.policy.load_state_dict(weights.policy)
        except RuntimeError:  # another action size: the policy's output layer does not fit
            raise ValueError(f"the run's policy does not act in {env}: its actions have shape "
                             f"{eval_env.action_space.shape}, the policy's another") from None
        return evaluate(eval_env, vae, sac, episodes, config.max_path_length, record=episodes)
    finally:
        eval_env.close()
