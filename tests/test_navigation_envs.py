import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rig  # noqa: F401
from rig.envs import make_env, resolve_env_id
from rig.envs.navigation import BLOCKED_BOXES, PointNavEnv, _blocked, render_frames

NAV_IDS = ["rig/NoWallNav-v0", "rig/MultiWallNav-v0", "rig/MultiColorNav-v0"]


@pytest.mark.parametrize("env_id", NAV_IDS)
def test_check_env(env_id):
    check_env(gym.make(env_id).unwrapped, skip_render_check=False)


@pytest.mark.parametrize("env_id", NAV_IDS)
def test_seeded_rollout_is_identical_twice(env_id):
    def rollout():
        env = gym.make(env_id)
        env.action_space.seed(3)
        obs, info = env.reset(seed=7)
        frames, goals = [obs], [info["goal_image"]]
        for _ in range(60):
            obs, _, _, truncated, info = env.step(env.action_space.sample())
            frames.append(obs)
            if truncated:
                obs, info = env.reset()
                goals.append(info["goal_image"])
        return np.stack(frames), np.stack(goals)

    a, b = rollout(), rollout()
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_short_names_and_episode_length():
    assert resolve_env_id("multiwall") == "rig/MultiWallNav-v0"
    with pytest.raises(ValueError, match="unknown env"):
        resolve_env_id("nope")
    env = make_env("nowall")
    env.reset(seed=0)
    steps = 0
    truncated = False
    while not truncated:
        _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        assert not terminated
        steps += 1
    assert steps == 50 and "goal_distance" in info and "position" in info


def test_walls_block_the_point():
    env = PointNavEnv(walls="multi")
    env.reset(seed=0)
    env._walls[:] = [True, False, False, False]  # left side only: x = -1.5, y in [-1.5, 1.5]
    env._position = np.array([-3.5, 0.0])
    for _ in range(10):
        _, _, _, _, info = env.step(np.array([1.0, 0.0], np.float32))
    x = info["position"][0]
    assert x == pytest.approx(BLOCKED_BOXES[0][0])  # stopped at the inflated wall's face
    env._position = np.array([-3.5, 3.5])  # above the wall the way is free
    for _ in range(10):
        _, _, _, _, info = env.step(np.array([1.0, 0.0], np.float32))
    assert info["position"][0] > 0


def test_starts_and_goals_never_inside_a_wall_and_15_layouts():
    env = PointNavEnv(walls="multi")
    layouts = set()
    for seed in range(600):
        _, info = env.reset(seed=seed)
        walls = info["walls"]
        layouts.add(tuple(walls))
        assert walls.sum() <= 3
        assert not _blocked(info["position"], walls) and not _blocked(info["goal_position"], walls)
    assert len(layouts) == 15


def test_goal_image_is_the_goal_state_rendered_and_colours_vary():
    env = PointNavEnv(walls="multi", random_color=True)
    colours = set()
    for seed in range(5):
        obs, info = env.reset(seed=seed)
        expected = render_frames(info["goal_position"][None], env._color[None], info["walls"][None])[0]
        np.testing.assert_array_equal(info["goal_image"], expected)
        colours.add(tuple(env._color))
        assert obs.shape == (48, 48, 3) and obs.dtype == np.uint8
    assert len(colours) == 5


def test_batched_render_matches_single():
    rng = np.random.default_rng(0)
    positions = rng.uniform(-4, 4, (8, 2))
    colours = rng.integers(0, 256, (8, 3)).astype(np.uint8)
    walls = rng.random((8, 4)) < 0.5
    batch = render_frames(positions, colours, walls)
    for i in range(8):
        np.testing.assert_array_equal(batch[i], render_frames(positions[i:i + 1], colours[i:i + 1], walls[i:i + 1])[0])
    # the disc moves with the point
    assert not np.array_equal(batch[0], render_frames(positions[:1] + 1.0, colours[:1], walls[:1])[0])
