"""Registered environments and the short names the CLI and the harness accept."""

from __future__ import annotations

import importlib
import importlib.machinery
import importlib.util
import os
import sys
import warnings

import gymnasium as gym
import numpy as np

from rig.conventions import IMAGE_SHAPE
from rig.errors import one_line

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
    """A short name, a registered gymnasium id, or `module:Id` as gymnasium.make reads it (the module is
    imported first, which registers Id); raises ValueError naming the choices."""
    if name in ENV_IDS:
        return ENV_IDS[name]
    module, colon, env_id = name.partition(":")
    if colon:
        _import_env_module(module, name)
    else:
        env_id = name
    if env_id in gym.registry:
        return env_id
    if colon:
        raise ValueError(f"env {name!r}: importing {module} registered no gymnasium id {env_id!r}")
    choices = ", ".join([*ENV_IDS, *CURRICULA])
    raise ValueError(f"unknown env {name!r}; choose one of {choices}, a registered gymnasium id or module:Id")


def _import_env_module(module: str, name: str) -> None:
    """Imports the module of a `module:Id` env; one that the import path lacks is taken from the current folder,
    as `python -m` there would take it. Only that module: the folder is not put on the import path, where a
    folder in it named like one of this project's packages (studies/) would hide that package."""
    try:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as error:
            top = module.partition(".")[0]
            spec = importlib.machinery.PathFinder.find_spec(top, [os.getcwd()])
            if error.name != top or spec is None:
                raise
            sys.modules[top] = importlib.util.module_from_spec(spec)
            try:
                spec.loader.exec_module(sys.modules[top])
            except BaseException:
                del sys.modules[top]
                raise
            importlib.import_module(module)
    except Exception as error:  # noqa: BLE001 - the user's module: not found, a syntax error, whatever it raises
        raise ValueError(f"env {name!r}: cannot import module {module!r}: {one_line(error)}") from None


def file_stem(name: str) -> str:
    """An env's name as it appears in a default file or folder name (runs/, <env>.db): `module:ns/Id` as
    `module-ns-Id`, so that neither a slash nor a colon gets into a path or a SQLite URL."""
    return name.replace(":", "-").replace("/", "-")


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
    """ValueError, one line, naming every part of the goal interface that env `name` lacks: a Box action space
    of one dimension in [-1, 1] (the SAC policy's tanh range), 48x48x3 uint8 observations, info["goal_image"]
    (48x48x3 uint8) at reset, and in every step's info GOAL_STEP_KEYS: scalars goal_distance and success, and
    vectors position and goal_position of one length, at least 2 (the coverage figures draw x and y)."""
    with warnings.catch_warnings():  # gymnasium's passive checker: its warnings would add lines to a refusal
        warnings.simplefilter("ignore")
        try:
            env = make_env(name)
        except ValueError:  # resolve_env_id's own line
            raise
        except Exception as error:  # noqa: BLE001 - the user's env constructor
            raise ValueError(f"env {name!r} cannot be made: {one_line(error)}") from None
        try:
            missing = _interface_problems(env)
        finally:
            env.close()
    if missing:
        raise ValueError(f"env {name!r} lacks the goal interface: {'; '.join(missing)}")


def _interface_problems(env: gym.Env) -> list[str]:
    actions, space, missing = env.action_space, env.observation_space, []
    if not (isinstance(actions, gym.spaces.Box) and len(actions.shape) == 1 and np.all(actions.low == -1)
            and np.all(actions.high == 1)):
        missing.append(f"a Box action space of shape (n,) in [-1, 1] (it has {actions})")
    if not (isinstance(space, gym.spaces.Box) and space.shape == FRAME_SHAPE and space.dtype == np.uint8):
        missing.append(f"48x48x3 uint8 observations (it has {type(space).__name__} {space.shape} {space.dtype})")
    try:
        obs, info = env.reset(seed=0)
    except Exception as error:  # noqa: BLE001 - the user's env
        return [*missing, f"reset(seed=0) raises {one_line(error)}"]
    if not missing:  # the space is right: what reset returns must be too
        missing += _not_image("the observation at reset", obs)
    missing += _not_image("info['goal_image'] at reset", info.get("goal_image", _ABSENT))
    try:
        actions.seed(0)
        *_, info = env.step(actions.sample())
    except Exception as error:  # noqa: BLE001 - the user's env
        return [*missing, f"step() raises {one_line(error)}"]
    absent = [key for key in GOAL_STEP_KEYS if key not in info]
    if absent:
        missing.append(f"{', '.join(f'info[{key!r}]' for key in absent)} at every step")
    for key in ("goal_distance", "success"):
        if key in info and np.ndim(info[key]) != 0:
            missing.append(f"info[{key!r}] a scalar (it has shape {np.shape(info[key])})")
    shapes = {key: np.shape(info[key]) for key in ("position", "goal_position") if key in info}
    if any(len(shape) != 1 or shape[0] < 2 for shape in shapes.values()) or len(set(shapes.values())) > 1:
        missing.append("info['position'] and info['goal_position'] vectors of one length >= 2 (they have shapes "
                       f"{', '.join(map(str, shapes.values()))})")
    return missing


FRAME_SHAPE = (*IMAGE_SHAPE[1:], IMAGE_SHAPE[0])
"""an observation's and a goal image's shape: rig.conventions.IMAGE_SHAPE, channels last"""
_ABSENT = object()


def _not_image(what: str, value) -> list[str]:
    if value is _ABSENT:
        return [what]
    if np.shape(value) != FRAME_SHAPE or getattr(value, "dtype", None) != np.uint8:
        dtype = getattr(value, "dtype", type(value).__name__)
        return [f"{what} a 48x48x3 uint8 array (it has shape {np.shape(value)} {dtype})"]
    return []


def make_env(name: str, max_path_length: int = MAX_PATH_LENGTH, **kwargs) -> gym.Env:
    return gym.make(resolve_env_id(name), max_episode_steps=max_path_length, **kwargs)
