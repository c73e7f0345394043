"""The MuJoCo robot envs: gymnasium conformance, determinism, outputs pinned, images, pushing, goals (reachable,
in view), the hand box, the arm."""

from __future__ import annotations

import hashlib
import itertools

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rig.envs  # noqa: F401 - registers the ids
from rig.envs import ENV_IDS, MAX_PATH_LENGTH, make_env, mujoco_gl, sawyer
from rig.envs.robot import (FINGER_RADIUS, GOAL_SEPARATION, HAND_Z, IMAGE_SIZE, PUCK_RADIUS, PUSH_REACH, TASKS,
                            RobotEnv, push_gap)

import mujoco  # noqa: E402 - after rig.envs.robot has chosen MUJOCO_GL

IDS = ["rig/Reach-v0", "rig/Push-v0", "rig/MultiPush-v0"]
INFO_KEYS = {"goal_distance", "hand_distance", "puck_distance", "success", "position", "goal_position"}


@pytest.fixture
def make():
    envs = []

    def _make(task: str, **kwargs) -> RobotEnv:
        envs.append(RobotEnv(task, **kwargs))
        return envs[-1]

    yield _make
    for env in envs:
        env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_check_env_and_interface(env_id):
    env = gym.make(env_id)
    try:
        check_env(env.unwrapped, skip_render_check=False)
        assert env.spec.max_episode_steps == MAX_PATH_LENGTH
        assert env.observation_space == gym.spaces.Box(0, 255, (48, 48, 3), np.uint8)
        # One action space for the whole curriculum reach -> push -> multipush.
        assert env.action_space == gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        obs, info = env.reset(seed=0)
        assert INFO_KEYS <= info.keys() and info["goal_image"].shape == (48, 48, 3)
        assert info["goal_image"].dtype == np.uint8
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert INFO_KEYS <= info.keys() and not terminated and not truncated
        assert reward == -info["goal_distance"]
        assert info["goal_distance"] == pytest.approx(info["hand_distance"] + info["puck_distance"])
        assert info["success"] == (info["goal_distance"] < 0.06)
    finally:
        env.close()


def test_short_names():
    assert {ENV_IDS[name] for name in ("reach", "push", "multipush")} == set(IDS)
    env = make_env("push")
    assert env.unwrapped.task_name == "push" and env.spec.max_episode_steps == MAX_PATH_LENGTH
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_seeded_rollouts_identical(env_id):
    def rollout():
        env = gym.make(env_id)
        obs, info = env.reset(seed=123)
        env.action_space.seed(7)
        frames, states = [obs, info["goal_image"]], [info["goal_position"]]
        for _ in range(20):
            obs, _, _, _, info = env.step(env.action_space.sample())
            frames.append(obs)
            states.append(np.concatenate([info["position"], info["puck_positions"].ravel()]))
        env.close()
        return np.stack(frames), np.concatenate(states)

    (frames_a, states_a), (frames_b, states_b) = rollout(), rollout()
    np.testing.assert_array_equal(frames_a, frames_b)
    np.testing.assert_array_equal(states_a, states_b)


# Seeded rollouts of main's code at 0a7804a, before issue 22's speed-ups, which had to leave every output as it
# was (experiments were running on the envs). The images depend on the rasteriser: their digests hold where they
# were made. The last bits of the arithmetic depend on the CPU: digests of the infos made on one machine did not
# hold on a Zen 4 EPYC with the same packages, so the infos are pinned as sums to 1e-7, which hold on any. The
# sums were made on that EPYC, where 0a7804a's code and today's gave the same infos to the last bit.
PINNED_RENDERER = ("llvmpipe (LLVM 15.0.6, 256 bits)", "4.5 (Compatibility Profile) Mesa 22.3.6")
PINNED_FRAMES = {"reach": "ec6d5da710171ee2", "push": "89d33c6102d9f5aa", "multipush": "05a59a4cb9d5b96d"}
# Summed over the steps: reward, goal, hand and puck distances, success, position, goal position, puck positions.
PINNED_INFO_SUMS = {
    "reach": [-16.081567841, 16.081567841, 16.081567841, 0.0, 0.0, 5.56450238545, 57.2268421512, -0.36772061338,
              50.158477419],
    "push": [-27.1939175055, 27.1939175055, 14.30011693, 12.8938005755, 0.0, 5.56450339168, 49.6925835707,
             -7.95059585626, 46.2284437532, -0.675925530501, 50.364240897],
    "multipush": [-27.7351457681, 27.7351457681, 8.61122643603, 19.1239193321, 0.0, 5.56447767376, 49.6925520336,
                  -1.23387215645, 45.0008214818, 6.45970208559, 53.8890411784, -3.98772471569, 48.123885124],
}


def _rollout(env: RobotEnv) -> tuple[str, np.ndarray]:
    """Two episodes (the second reset unseeded) of actions that hit the box's walls and, biased away from the
    robot, push pucks: the digest of their frames, and their rewards and infos summed over the steps."""
    rng = np.random.default_rng(3)
    frames, infos = hashlib.sha256(), []
    for episode in range(2):
        obs, info = env.reset(seed=11 if episode == 0 else None)
        frames.update(obs.tobytes())
        frames.update(info["goal_image"].tobytes())
        for _ in range(40):
            obs, reward, _, _, info = env.step((rng.uniform(-1.2, 1.2, 3) + (0, 0.4, 0)).astype(np.float32))
            frames.update(obs.tobytes())
            infos.append([reward, info["goal_distance"], info["hand_distance"], info["puck_distance"],
                          info["success"], *info["position"], *info["goal_position"],
                          *info["puck_positions"].ravel()])
    return frames.hexdigest()[:16], np.sum(infos, axis=0)


@pytest.mark.parametrize("task", ["reach", "push", "multipush"])
def test_outputs_as_pinned(make, task):
    frames, info_sums = _rollout(make(task))
    np.testing.assert_allclose(info_sums, PINNED_INFO_SUMS[task], rtol=1e-7, atol=1e-9)
    from OpenGL import GL  # after a render: env's context is current

    renderer = (GL.glGetString(GL.GL_RENDERER).decode(), GL.glGetString(GL.GL_VERSION).decode())
    if renderer != PINNED_RENDERER:
        pytest.skip(f"frames pinned on {PINNED_RENDERER}, this is {renderer}")
    assert frames == PINNED_FRAMES[task]


def test_images_change_with_hand_and_puck(make):
    env = make("reach")
    obs, _ = env.reset(seed=0)
    moved, _, _, _, _ = env.step(np.array([1.0, 0.0, 0.0]))
    assert np.abs(moved.astype(int) - obs).sum() > 0

    env = make("multipush")
    env.reset(seed=0)
    hand = env.hand_position
    base = env.render_state(hand, env.puck_starts)
    for i in range(env.n_pucks):
        pucks = env.puck_starts.copy()
        pucks[i, 1] += 0.08
        assert (np.abs(env.render_state(hand, pucks).astype(int) - base).sum(axis=-1) > 30).sum() >= 10


def test_hand_pushes_puck(make):
    env = make("push")
    env.reset(seed=0)
    start = env.puck_positions[0].copy()
    for _ in range(10):
        _, _, _, _, info = env.step(np.array([0.0, 1.0, 0.0]))  # through the puck, away from the robot
    moved = info["puck_positions"][0] - start
    assert moved[1] > 0.05 and abs(moved[0]) < 0.01
    # A hand that stays clear of the puck leaves it where it is.
    env.reset(seed=0)
    for _ in range(10):
        _, _, _, _, info = env.step(np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(info["puck_positions"][0], start, atol=1e-6)


@pytest.mark.parametrize("task", ["reach", "push", "multipush"])
def test_goal_image_is_the_goal_state(make, task):
    env = make(task)
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        np.testing.assert_array_equal(info["goal_position"], env.goal_hand[:2])
        # Rendering the goal state left the live scene alone...
        np.testing.assert_array_equal(env.render(), obs)
        # ...and the live scene put in the goal state shows exactly the goal image.
        env.set_positions(env.goal_hand, env.goal_pucks)
        np.testing.assert_array_equal(env.render(), info["goal_image"])
        assert env._info()["goal_distance"] == pytest.approx(0.0, abs=1e-9)
        assert env._info()["success"]


def test_goal_ranges(make):
    env = make("multipush")
    points = []
    for seed in range(300):
        env.reset(seed=seed)
        points.append(np.vstack([env.goal_hand[None, :2], env.goal_pucks]))
    points = np.stack(points)  # (episodes, hand + 2 pucks, xy)
    for a, b in ((0, 1), (0, 2), (1, 2)):
        assert np.linalg.norm(points[:, a] - points[:, b], axis=-1).min() > GOAL_SEPARATION
    assert np.all(np.abs(points[:, 0, 0]) <= 0.05)
    assert np.all((points[:, 1, 0] >= 0) & (points[:, 1, 0] <= 0.2))
    assert np.all((points[:, 2, 0] >= -0.2) & (points[:, 2, 0] <= 0))
    assert np.all((points[:, 1:, 1] >= 0.5) & (points[:, 1:, 1] <= 0.7))

    env = make("push")
    goals = np.array([[*env.reset(seed=s)[1]["goal_position"], *env.goal_pucks[0]] for s in range(200)])
    hand = TASKS["push"]
    assert goals.min(axis=0) == pytest.approx([*hand.hand_low[:2], -0.2, 0.5], abs=0.02)
    assert goals.max(axis=0) == pytest.approx([*hand.hand_high[:2], 0.2, 0.7], abs=0.02)


def _goals(env: RobotEnv, count: int) -> tuple[np.ndarray, np.ndarray]:
    """`count` goals (hand xyz, pucks xy) as reset samples them."""
    env.reset(seed=0)
    goals = [env._sample_goal() for _ in range(count)]
    return np.array([hand for hand, _ in goals]), np.array([pucks for _, pucks in goals])


@pytest.mark.parametrize("task", ["reach", "push", "multipush"])
def test_every_goal_reachable(make, task):
    env = make(task)
    hands, pucks = _goals(env, 1000)
    # The hand goal is in the hand box, which the mocap is clipped to.
    assert np.all(hands >= env.hand_low) and np.all(hands <= env.hand_high)
    for i in range(env.n_pucks):
        # A hand in its box can touch the puck's far side at the goal: it can push it there.
        assert push_gap(pucks[:, i], env.hand_low, env.hand_high).max() < PUSH_REACH
        # The hand goal is outside the puck, and the pucks' goals are apart.
        assert np.linalg.norm(hands[:, :2] - pucks[:, i], axis=1).min() > PUCK_RADIUS + FINGER_RADIUS
        for j in range(i):
            assert np.linalg.norm(pucks[:, i] - pucks[:, j], axis=1).min() >= 2 * PUCK_RADIUS


def _pixels(env: RobotEnv, points: np.ndarray) -> np.ndarray:
    """(column, row) in the 48x48 image of world points, through the camera MuJoCo renders with."""
    env.render()
    scene = env._renderer.scene
    camera = mujoco.mjv_averageCamera(scene.camera[0], scene.camera[1])  # the eyes' mean: mono rendering
    forward, up = np.array(camera.forward), np.array(camera.up)
    relative = points - np.array(camera.pos)
    scale = camera.frustum_near / camera.frustum_top / (relative @ forward)  # square image: top = half-width
    return (1 + np.stack([relative @ np.cross(forward, up), -(relative @ up)], axis=-1) * scale[:, None]) * IMAGE_SIZE / 2


@pytest.mark.parametrize("task", ["reach", "push", "multipush"])
def test_every_goal_in_view(make, task):
    """The default camera sees the whole fingers at every corner of the hand box and whole pucks at every
    corner of their goal boxes."""
    env = make(task)
    finger = np.array(list(itertools.product((-0.01, 0.01), (-0.015, 0.015), (-0.045, 0.045))))
    points = [corner + finger for corner in itertools.product(*zip(env.hand_low, env.hand_high))]
    rim = np.array(list(itertools.product((-PUCK_RADIUS, PUCK_RADIUS), repeat=2)))
    for low, high in env.puck_goal_ranges:
        for corner in itertools.product(*zip(low, high)):
            points += [np.column_stack([corner + rim, np.full(len(rim), z)]) for z in (0.0, 0.042)]
    pixels = _pixels(env, np.vstack(points))
    assert pixels.min() > 0.5 and pixels.max() < IMAGE_SIZE - 0.5


def test_objects_large_in_the_image(make):
    """At the far edge of the goals a puck still covers dozens of pixels, and the arm many more."""
    env = make("multipush")
    renderer = mujoco.Renderer(env.model, IMAGE_SIZE, IMAGE_SIZE)
    renderer.enable_segmentation_rendering()
    env.set_positions((0.0, env.hand_high[1], HAND_Z), [(0.2, 0.5), (-0.2, 0.5)])
    renderer.update_scene(env.data, camera=env.camera)
    bodies = env.model.geom_bodyid[renderer.render()[..., 0]]
    renderer.close()
    for i in range(env.n_pucks):
        assert (bodies == env.model.body(f"puck{i}").id).sum() >= 20
    arm = np.isin(bodies, [env.model.body(name).id for name in ("right_l4", "right_l5", "right_l6", "right_hand")])
    assert arm.sum() >= 100
    assert (bodies == env.model.body("gripper").id).sum() >= 4  # the fingers


@pytest.mark.parametrize("task", ["reach", "push"])
def test_arm_holds_the_hand(make, task):
    """After any path the gripper is at the hand, pointing down, in the Sawyer's joint ranges, in the one
    pose a state has (the goal image's)."""
    env = make(task)
    env.reset(seed=2)
    rng = np.random.default_rng(2)
    gripper = env.model.body("gripper").id
    arm = env.arm.qpos
    low, high = np.array(sawyer.JOINT_RANGES).T
    for action in [*rng.uniform(-1, 1, (60, 3)), *np.tile([1.0, 1.0, 1.0], (15, 1))]:
        env.step(action)
        np.testing.assert_allclose(env.data.xpos[gripper], env.hand_position, atol=sawyer.ArmPoser.TOLERANCE)
        assert abs(np.dot(env.data.xquat[gripper], sawyer.GRIPPER_DOWN)) == pytest.approx(1.0, abs=1e-9)
        assert np.all(env.data.qpos[arm] > low) and np.all(env.data.qpos[arm] < high)
    tracked = env.data.qpos[arm].copy()
    env.set_positions(env.hand_position, env.puck_positions)
    np.testing.assert_allclose(env.data.qpos[arm], tracked, atol=1e-4)


@pytest.mark.parametrize("task", ["reach", "push", "multipush"])
def test_hand_stays_in_box(make, task):
    env = make(task)
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    # Saturated runs into every corner of the box (actions beyond [-1, 1] too), then random actions.
    corners = [np.array([sx, sy, sz]) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    actions = [3 * corner for corner in corners for _ in range(25)] + list(rng.uniform(-1, 1, (50, 3)))
    positions = []
    for action in actions:
        env.step(action)
        positions.append(env.hand_position)
    positions = np.array(positions)
    tolerance = 0.003  # the welded hand lags its clipped mocap target by about a millimetre
    assert np.all(positions >= env.hand_low - tolerance) and np.all(positions <= env.hand_high + tolerance)
    assert np.all(env.data.mocap_pos[0] >= env.hand_low) and np.all(env.data.mocap_pos[0] <= env.hand_high)
    # The walls were reached.
    assert np.all(positions[:, :2].max(axis=0) > env.hand_high[:2] - 0.005)
    assert np.all(positions[:, :2].min(axis=0) < env.hand_low[:2] + 0.005)
    if task != "reach":
        np.testing.assert_allclose(positions[:, 2], HAND_Z, atol=1e-3)  # the z action is ignored


def test_workspace_scale_and_camera(make):
    small, large = make("reach", workspace_scale=0.5), make("reach", workspace_scale=2.0)
    base = make("reach")
    np.testing.assert_allclose(small.hand_high[:2] - small.hand_low[:2], [0.2, 0.1])
    np.testing.assert_allclose(large.hand_high[:2] - large.hand_low[:2], [0.8, 0.4])
    np.testing.assert_allclose(large.hand_low[2], base.hand_low[2])  # z range stays
    np.testing.assert_allclose((large.hand_low + large.hand_high) / 2, (base.hand_low + base.hand_high) / 2)
    with pytest.raises(ValueError, match="inside a puck"):
        make("push", workspace_scale=0.5)  # the hand would start inside the puck
    with pytest.raises(ValueError, match="beyond the hand's reach"):
        make("push", workspace_scale=2.0)  # the puck goal box's corners would leave the hand's reach
    turned = make("reach", camera_azimuth=240.0, camera_elevation=-60.0, camera_distance=0.5)
    obs_base, _ = base.reset(seed=0)
    obs_turned, _ = turned.reset(seed=0)
    assert np.abs(obs_base.astype(int) - obs_turned).sum() > 0


def test_gl_error_names_the_package(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    monkeypatch.setattr(mujoco_gl, "_failure", None)
    monkeypatch.setattr(mujoco_gl, "_late", False)
    monkeypatch.setitem(mujoco_gl._PROBES, "egl", lambda: "libEGL.so.1 not found (Debian package libegl1)")
    monkeypatch.setitem(mujoco_gl._PROBES, "osmesa", lambda: "libOSMesa not found (Debian package libosmesa6)")
    monkeypatch.setattr(mujoco_gl, "_mujoco_imported", lambda: False)
    assert mujoco_gl.select() is None
    with pytest.raises(RuntimeError, match="libegl1.*libosmesa6") as error:
        mujoco_gl.require()
    assert "\n" not in str(error.value)
    # The first backend that works is chosen, EGL first.
    monkeypatch.setitem(mujoco_gl._PROBES, "osmesa", lambda: None)
    assert mujoco_gl.select() == "osmesa"
    mujoco_gl.require()
    # mujoco imported first: too late to choose, and the renderer's error says so.
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.setattr(mujoco_gl, "_mujoco_imported", lambda: True)
    assert mujoco_gl.select() is None
    mujoco_gl.require()
    assert "MUJOCO_GL=egl" in str(mujoco_gl.render_error(RuntimeError("no context")))


def _reset_sum(queue):
    env = RobotEnv("push")
    queue.put(int(env.reset(seed=0)[0].sum()))
    env.close()


def test_fork_after_rendering(make):
    """A process that has rendered can still fork envs (llvmpipe kept single-threaded)."""
    import multiprocessing

    obs, _ = make("push").reset(seed=0)
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    child = context.Process(target=_reset_sum, args=(queue,))
    child.start()
    try:
        assert queue.get(timeout=30) == int(obs.sum())
    finally:
        child.join(timeout=5)
        if child.is_alive():
            child.kill()


def test_the_arms_solver_is_numpys_solve():
    from rig.envs.sawyer import _solve

    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((6, 6)), rng.standard_normal(6)
    assert np.array_equal(_solve(a, b), np.linalg.solve(a, b))
