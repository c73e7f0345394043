import numpy as np
import pytest

from rig.buffer import LatentReplayBuffer

D = 2


def make_buffer(capacity=1000, seed=0):
    return LatentReplayBuffer(capacity, (4, 4, 3), action_dim=2, latent_dim=D, rng=np.random.default_rng(seed))


def add(buffer, steps, tag):
    """A trajectory whose frame k is filled with tag + k and whose latent k is (tag + k, 0)."""
    frames = np.stack([np.full((4, 4, 3), (tag + k) % 256, np.uint8) for k in range(steps + 1)])
    latents = np.stack([np.array([tag + k, 0.0], np.float32) for k in range(steps + 1)])
    actions = np.full((steps, 2), tag, np.float32)
    buffer.add_trajectory(frames, latents, actions, goal=np.array([0.0, float(tag)], np.float32))


def test_frames_stored_once():
    buffer = make_buffer()
    add(buffer, 50, 0)
    assert len(buffer) == 50
    assert len(buffer.frames) == 51  # T + 1 frames for T transitions, not 2T


def test_trim_drops_oldest_whole_trajectories():
    buffer = make_buffer(capacity=100)
    for tag in (0, 100, 200):
        add(buffer, 40, tag)
    # 120 > 100: the oldest trajectory (tag 0) goes whole, leaving 80
    assert len(buffer) == 80
    assert set(np.unique(buffer.actions.view()[:, 0])) == {100.0, 200.0}
    buffer.set_capacity(50)
    assert len(buffer) == 40 and set(np.unique(buffer.actions.view()[:, 0])) == {200.0}
    buffer.set_capacity(10)  # the newest trajectory is always kept
    assert len(buffer) == 40


def test_growth_drops_nothing():
    buffer = make_buffer(capacity=80)
    add(buffer, 40, 0)
    add(buffer, 40, 100)
    buffer.set_capacity(1000)
    add(buffer, 40, 200)
    assert len(buffer) == 120


def test_storage_follows_live_size():
    buffer = make_buffer(capacity=100)
    for tag in range(50):
        add(buffer, 50, tag)
    assert len(buffer) == 100
    assert buffer.frames.view().shape[0] == 102
    assert buffer.frames.nbytes <= 3 * 102 * 4 * 4 * 3  # bounded by the live size, not by all ever added


def test_relabel_fractions_and_rewards():
    buffer = make_buffer()
    for tag in (0, 100, 200):
        add(buffer, 50, tag)
    batch = buffer.sample(1000, rollout_fraction=0.2, prior_fraction=0.5)
    goal, next_obs = batch.goal.numpy(), batch.next_obs.numpy()
    rollout_goal = np.array([[0.0, a] for a in batch.action.numpy()[:, 0]])
    # first 20%: the rollout goal of the transition
    np.testing.assert_array_equal(goal[:200], rollout_goal[:200])
    # next 50%: prior samples, not rollout goals, roughly N(0, I)
    assert not np.any(np.all(goal[200:700] == rollout_goal[200:700], axis=1))
    assert abs(goal[200:700].mean()) < 0.15 and abs(goal[200:700].std() - 1) < 0.1
    # last 30%: a future s' latent of the same trajectory, at or after this step
    future_step = goal[700:, 0] - next_obs[700:, 0]
    trajectory_start = batch.action.numpy()[700:, 0]
    assert np.all(future_step >= 0) and np.all(goal[700:, 1] == 0)
    assert np.all(goal[700:, 0] <= trajectory_start + 50)  # never past the episode's last frame
    assert future_step.max() > 10  # really spread over the future, not just the next step
    np.testing.assert_allclose(batch.reward.numpy(), -np.linalg.norm(next_obs - goal, axis=1), rtol=1e-6)
    # s and s' are consecutive frames of the trajectory
    np.testing.assert_array_equal(next_obs[:, 0] - batch.obs.numpy()[:, 0], 1.0)


def test_rewards_use_current_latents():
    buffer = make_buffer()
    add(buffer, 50, 0)
    buffer.refresh_latents(lambda frames: np.full((len(frames), D), 7.0, np.float32))
    batch = buffer.sample(100, rollout_fraction=0.0, prior_fraction=0.0)  # all future: goal latent is 7 too
    assert np.all(batch.obs.numpy() == 7.0)
    np.testing.assert_array_equal(batch.reward.numpy(), 0.0)


def test_vae_sees_next_observations_in_disjoint_stable_halves():
    buffer = make_buffer(capacity=60)
    add(buffer, 30, 0)  # frame values 0..30: s_0 = 0, s' of transitions 0..29 = 1..30
    add(buffer, 30, 31)  # s_0 = 31, s' = 32..61
    halves = [set(buffer.sample_frames(2000, half=h)[:, 0, 0, 0].tolist()) for h in (0, 1)]
    assert not halves[0] & halves[1]  # the VAE is never tested on what it trains on
    assert halves[0] | halves[1] == set(range(1, 31)) | set(range(32, 62))  # every s', and never an s_0
    add(buffer, 30, 62)  # trims the first trajectory: an image keeps its half (parity of absolute indices)
    later = set(buffer.sample_frames(2000, half=1)[:, 0, 0, 0].tolist())
    assert later & set(range(32, 62)) == halves[1] & set(range(32, 62))


def test_terminal_flag_marks_only_the_last_transition_of_a_terminated_trajectory():
    buffer = make_buffer()
    add(buffer, 5, 0)
    frames, latents = np.zeros((4, 4, 4, 3), np.uint8), np.zeros((4, D), np.float32)
    buffer.add_trajectory(frames, latents, np.zeros((3, 2), np.float32), np.zeros(D, np.float32), terminated=True)
    np.testing.assert_array_equal(buffer.terminal.view(), [0, 0, 0, 0, 0, 0, 0, 1])
    batch = buffer.sample(500, 0.2, 0.5)
    assert set(batch.done.numpy().tolist()) == {0.0, 1.0}


def test_nbytes_counts_what_is_held_not_the_room_allocated():
    buffer = make_buffer(capacity=40)
    add(buffer, 40, 0)
    held = buffer.nbytes
    per_transition = 2 * 4 + D * 4 + 4 + 8 + 8  # action, goal, terminal, next-frame and episode indices
    assert held == 41 * (4 * 4 * 3 + D * 4) + 40 * per_transition
    add(buffer, 40, 100)  # replaces the first trajectory; the arrays keep their room, nbytes does not grow
    assert buffer.nbytes == held


def test_bad_trajectory():
    with pytest.raises(ValueError, match="T \\+ 1 frames"):
        make_buffer().add_trajectory(np.zeros((3, 4, 4, 3), np.uint8), np.zeros((3, D), np.float32),
                                     np.zeros((3, 2), np.float32), np.zeros(D, np.float32))
