"""Registered environments and the short names the CLI and the harness accept."""

from __future__ import annotations

import gymnasium as gym

MAX_PATH_LENGTH = 50

ENV_IDS = {
    "nowall": "rig/NoWallNav-v0",
    "multiwall": "rig/MultiWallNav-v0",
    "multicolor": "rig/MultiColorNav-v0",
    "reach": "rig/Reach-v0",
    "push": "rig/Push-v0",
    "multipush": "rig/MultiPush-v0",
}

_NAV = "rig.envs.navigation:PointNavEnv"
_KWARGS = {
    "rig/NoWallNav-v0": {"walls": "none"},
    "rig/MultiWallNav-v0": {"walls": "multi"},
    "rig/MultiColorNav-v0": {"walls": "multi", "random_color": True},
}
for _id, _kwargs in _KWARGS.items():
    if _id not in gym.registry:
        gym.register(_id, entry_point=_NAV, kwargs=_kwargs, max_episode_steps=MAX_PATH_LENGTH)

# MuJoCo table-top tasks; importing rig.envs.robot (at the first make) picks MUJOCO_GL.
_ROBOT = "rig.envs.robot:RobotEnv"
_ROBOT_KWARGS = {
    "rig/Reach-v0": {"task": "reach"},
    "rig/Push-v0": {"task": "push"},
    "rig/MultiPush-v0": {"task": "multipush"},
}
for _id, _kwargs in _ROBOT_KWARGS.items():
    if _id not in gym.registry:
        gym.register(_id, entry_point=_ROBOT, kwargs=_kwargs, max_episode_steps=MAX_PATH_LENGTH)


# The agent is not told of a switch: VAE, buffer and policy carry on. Switch epochs are the paper's,
# multiplied by the config's curriculum_scale. Every stage of a curriculum has the same action space.
CURRICULA: dict[str, tuple[tuple[int, str], ...]] = {
    "nav-curriculum": ((0, "nowall"), (50, "multiwall"), (100, "multicolor")),
    "robot-curriculum": ((0, "reach"), (100, "push"), (200, "multipush")),
}


def resolve_env_id(name: str) -> str:
    """A short name or any registered gymnasium id; raises ValueError naming the choices."""
    if name in ENV_IDS:
        return ENV_IDS[name]
    if name in gym.registry:
        return name
    choices = ", ".join([*ENV_IDS, *CURRICULA])
    raise ValueError(f"unknown env {name!r}; choose one of {choices} or a registered gymnasium id")


def env_schedule(name: str, scale: float = 1.0) -> tuple[tuple[int, str], ...]:
    """(first epoch, env name) of each stage: one stage for a plain env, several for a curriculum."""
    if name not in CURRICULA:
        if name not in ENV_IDS:  # a user's gymnasium id: checked once here, not at every epoch's envs
            check_goal_interface(name)
        return ((0, name),)
    return tuple((round(start * scale), stage) for start, stage in CURRICULA[name])


GOAL_STEP_KEYS = ("goal_distance", "success", "position", "goal_position")
"""what the trainer reads from every step's info"""


def check_goal_interface(name: str) -> None:
    """ValueError naming every part of the goal interface that env `name` lacks: 48x48x3 uint8
    observations, info["goal_image"] at reset, and GOAL_STEP_KEYS in every step's info."""
    env = make_env(name)
    try:
        space, missing = env.observation_space, []
        if not (isinstance(space, gym.spaces.Box) and space.shape == (48, 48, 3) and space.dtype == "uint8"):
            missing.append(f"48x48x3 uint8 observations (it has {type(space).__name__} {space.shape} {space.dtype})")
        _, info = env.reset(seed=0)
        if "goal_image" not in info:
            missing.append("info['goal_image'] at reset")
        *_, info = env.step(env.action_space.sample())
        absent = [f"info[{key!r}]" for key in GOAL_STEP_KEYS if key not in info]
        if absent:
            missing.append(f"{', '.join(absent)} at every step")
    finally:
        env.close()
    if missing:
        raise ValueError(f"env {name!r} lacks the goal interface: {'; '.join(missing)}")


def make_env(name: str, max_path_length: int = MAX_PATH_LENGTH, **kwargs) -> gym.Env:
    return gym.make(resolve_env_id(name), max_episode_steps=max_path_length, **kwargs)
