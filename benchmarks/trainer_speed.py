"""Throughput of the trainer's parts, side by side in one run.

- SAC gradient updates per second (replay sampling included on both sides) against
  Stable-Baselines3's SAC with the same network sizes, batch size and thread count.
- Navigation frames per second, one env stepping and batched rendering.
- VAE training steps per second.
- The share of one quick-profile epoch's time spent in each phase.
- The CPU seconds of one quick trial that pretrains its VAE and of one that finds it in the cache, at
  today's quick and at its earlier VAE settings, amortised as a study runs them.
- With a GPU: SAC at the paper's sizes against SB3 on the same GPU, VAE steps/s and one paper-profile
  epoch's phases there (benchmarks.gpu_check measures more, for the issue's closing note).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch

from benchmarks.robot_render import _rate


class _LatentStateEnv:
    """Only the spaces SB3 builds its networks from: the state is [z_s, z_g]."""

    def __new__(cls, state_dim: int, action_dim: int):
        import gymnasium as gym

        class Env(gym.Env):
            observation_space = gym.spaces.Box(-np.inf, np.inf, (state_dim,), np.float32)
            action_space = gym.spaces.Box(-1, 1, (action_dim,), np.float32)

            def reset(self, *, seed=None, options=None):
                return np.zeros(state_dim, np.float32), {}

        return Env()


def _sac_rates(hidden: tuple[int, ...], batch_size: int, updates: int, bf16: bool = False,
               device: str = "cpu", sb3: bool = True) -> tuple[float, float]:
    """(rig's, SB3's) updates/s; SB3's is NaN when `sb3` is False."""
    from rig.buffer import LatentReplayBuffer
    from rig.sac import SAC

    latent, action_dim, transitions = 4, 2, 20_000
    rng = np.random.default_rng(0)

    buffer = LatentReplayBuffer(transitions, (1, 1, 1), action_dim, latent, rng, device)
    for _ in range(transitions // 50):
        buffer.add_trajectory(np.zeros((51, 1, 1, 1), np.uint8), rng.standard_normal((51, latent), np.float32),
                              rng.uniform(-1, 1, (50, action_dim)).astype(np.float32),
                              rng.standard_normal(latent, np.float32))
    ours = SAC(latent, action_dim, hidden, policy_lr=1e-3, q_lr=1e-3, alpha_lr=1e-3, gamma=0.99, tau=1e-3, bf16=bf16,
               device=device)

    def our_update():
        ours.update(buffer.sample(batch_size, 0.2, 0.5))

    our_update()  # warm-up
    ours_rate = _timed(lambda: [our_update() for _ in range(updates)], updates, device)
    if not sb3:
        return ours_rate, float("nan")
    from stable_baselines3 import SAC as SB3SAC
    from stable_baselines3.common.logger import configure

    theirs = SB3SAC("MlpPolicy", _LatentStateEnv(2 * latent, action_dim), batch_size=batch_size,
                    buffer_size=transitions, learning_starts=0, policy_kwargs=dict(net_arch=list(hidden)),
                    device=device, seed=0)
    theirs.set_logger(configure(None, []))
    for _ in range(transitions):
        obs = rng.standard_normal((1, 2 * latent)).astype(np.float32)
        theirs.replay_buffer.add(obs, obs, rng.uniform(-1, 1, (1, action_dim)), np.array([-1.0]),
                                 np.array([False]), [{}])

    theirs.train(gradient_steps=5, batch_size=batch_size)  # warm-up
    theirs_rate = _timed(lambda: theirs.train(gradient_steps=updates, batch_size=batch_size), updates, device)
    return ours_rate, theirs_rate


def _timed(fn, count: int, device: str = "cpu", repeats: int = 3) -> float:
    """Calls per second, the best of `repeats`; on CUDA until the queued work has run."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        if device.startswith("cuda"):
            torch.cuda.synchronize(device)
        best = min(best, time.perf_counter() - start)
    return count / best


def _navigation_lines() -> list[str]:
    from rig.envs import make_env
    from rig.envs.navigation import render_frames

    env = make_env("multiwall")
    env.reset(seed=0)
    actions = iter(np.random.default_rng(0).uniform(-1, 1, (30_000, 2)).astype(np.float32))

    def step():
        if env.step(next(actions))[3]:
            env.reset()

    single = _rate(3000, step)
    rng = np.random.default_rng(0)
    positions, colors, walls = rng.uniform(-4, 4, (1024, 2)), np.full((1024, 3), 200, np.uint8), rng.random((1024, 4)) < 0.5
    batched = 1024 * _rate(15, lambda: render_frames(positions, colors, walls))
    return [f"navigation: {single:7.0f} env steps/s (one env, multiwall), {batched:7.0f} frames/s batched (1024 a call)"]


def _vae_line(device: str = "cpu", steps: int = 30) -> str:
    """Training steps/s on a batch already where the buffer keeps it (train_step waits for its loss)."""
    from rig.vae import ConvVAE, VAETrainer

    trainer = VAETrainer(ConvVAE(4).to(device), beta=5.0, lr=1e-3)
    frames = torch.from_numpy(np.random.default_rng(0).integers(0, 256, (128, 48, 48, 3), dtype=np.uint8)).to(device)
    trainer.train_step(frames)  # warm-up
    rate = _rate(steps, lambda: trainer.train_step(frames))
    return f"VAE on {device}: {rate:6.1f} training steps/s at batch 128 ({rate * 128:7.0f} images/s)"


def _epoch_share_lines(profile: str = "quick", device: str = "cpu", threads: int = 1,
                       envs: tuple[str, ...] = ("nowall", "push"), epochs: int = 3) -> list[str]:
    """Each phase's share of `epochs` epochs of `profile` (fixed mode: the reference counts at paper) per env."""
    from rig.config import make_config
    from rig.envs.robot import RobotEnv
    from rig.trainer import train

    # Time spent inside MuJoCo's renderer, counted by wrapping it for this benchmark only.
    render_s = [0.0]
    original = RobotEnv._render_data

    def timed_render(self, data):
        start = time.perf_counter()
        frame = original(self, data)
        render_s[0] += time.perf_counter() - start
        return frame

    RobotEnv._render_data = timed_render
    lines = []
    phases = ("explore_s", "update_s", "eval_s", "vae_s")
    try:
        for env in envs:
            # Render time at each epoch's end: the difference between the first and the last spans
            # epochs 1 and 2 only, not the warm-up and pretraining renders before epoch 0.
            marks: list[float] = []
            mode = "fixed" if profile == "paper" else "autotune"
            config = make_config(profile, env=env, mode=mode, epochs=epochs, threads=threads, device=device)
            ran = train(config, lambda stats: marks.append(render_s[0])).epochs
            wall = sum(e.wall_s for e in ran)
            shares = ", ".join(f"{p[:-2]} {100 * sum(getattr(e, p) for e in ran) / wall:4.1f}%" for p in phases)
            line = f"{profile} epoch on {env:6s} ({device}): {wall / len(ran):6.2f} s each; {shares}"
            if env == "push":
                line += f"; rendering {100 * (marks[-1] - marks[0]) / sum(e.wall_s for e in ran[1:]):4.1f}%"
            lines.append(line)
    finally:
        RobotEnv._render_data = original
    return lines


EARLIER_QUICK = dict(vae_pretrain_images=1000, vae_pretrain_epochs=25, vae_batches=30)
"""quick's VAE settings before its VAE trained enough for L to be the paper's (issue 21), to cost side by side"""


def _trial_lines(threads: int = 1) -> list[str]:
    """CPU seconds of one quick trial (nowall, fixed mode at quick's reference counts) that pretrains its VAE
    and of the same trial from the pretrained-VAE cache (the same run, bit for bit), at today's quick and at
    its earlier VAE settings, each amortised as a 40 + 40 TPE study runs it; and, where the CPU computes
    bfloat16 natively, the trial with the VAE in bfloat16 (SAC's bfloat16 is slower at quick's sizes)."""
    import tempfile

    from rig import precision
    from rig.config import make_config
    from rig.pretrain_cache import PretrainCache
    from rig.trainer import train

    config = make_config("quick", mode="fixed", threads=threads)
    runs = [dataclasses.replace(config, **EARLIER_QUICK)] * 2 + [config] * 2
    if precision.native("cpu"):
        runs.append(dataclasses.replace(config, vae_bf16=True))
    with tempfile.TemporaryDirectory() as folder:
        cache, cpu, results = PretrainCache(folder), [], []
        for run_config in runs:
            start = time.process_time()
            results.append(train(run_config, pretrain_cache=cache))
            cpu.append(time.process_time() - start)
    ran = results[3].epochs
    phases = {p[:-2]: sum(getattr(e, p) for e in ran) for p in ("explore_s", "update_s", "eval_s", "vae_s")}
    shares = ", ".join(f"{name} {seconds:.1f} s" for name, seconds in phases.items())
    # Earlier, TPE trial k shared its VAE with the other study's trial k (half the trials pretrained); now the
    # 80 trials of both studies share one. A confirmation seed serves 5 methods, then and now.
    earlier, today = 0.5 * cpu[0] + 0.5 * cpu[1], cpu[2] / 80 + cpu[3] * 79 / 80
    lines = [f"quick trial (nowall, fixed, N_e = N_theta = 300, N_b = 30,000): {cpu[2]:5.1f} CPU-s pretraining its VAE "
             f"(L {results[2].pretrain.neg_elbo:,.0f}), {cpu[3]:5.1f} from the cache; epochs' wall: {shares}",
             f"quick trial at the earlier VAE settings ({', '.join(f'{k} {v}' for k, v in EARLIER_QUICK.items())}): "
             f"{cpu[0]:5.1f} CPU-s pretraining (L {results[0].pretrain.neg_elbo:,.0f}), {cpu[1]:5.1f} from the cache",
             f"a trial amortised over a 40 + 40 TPE study: {today:5.1f} CPU-s today (one pretraining for the search), "
             f"{earlier:5.1f} at the earlier settings (one per seed), ratio {today / earlier:.2f}x (target <= 2x); "
             f"in a confirmation study (a pretraining per seed, 5 methods): {0.2 * cpu[2] + 0.8 * cpu[3]:5.1f} "
             f"against {0.2 * cpu[0] + 0.8 * cpu[1]:5.1f}"]
    if len(cpu) < 5:
        return lines + ["quick trial in bfloat16: skipped, this CPU has no AMX or AVX-512 BF16 (it would only be slower)"]
    fp32, bf16 = results[2], results[4]
    final = [sum(e.image_distance for e in r.epochs[-3:]) / 3 for r in (fp32, bf16)]
    return lines + [f"quick trial with the VAE in bfloat16 (pretraining it): {cpu[4]:5.1f} CPU-s against "
                    f"float32's {cpu[2]:5.1f} ({cpu[2] / cpu[4]:.2f}x); pretrained L {bf16.pretrain.neg_elbo:,.0f} "
                    f"vs {fp32.pretrain.neg_elbo:,.0f}, image distance over the last 3 epochs {final[1]:.2f} vs "
                    f"{final[0]:.2f} (one seed: training in bfloat16 takes another path)"]


def run(threads: int = 1) -> list[str]:
    torch.set_num_threads(threads)
    lines = [f"torch {torch.__version__}, {threads} thread(s)"]
    for label, hidden, batch, updates in (("paper", (400, 300), 1024, 100), ("quick", (128, 128), 256, 300)):
        for bf16 in (False, True):
            ours, theirs = _sac_rates(hidden, batch, updates, bf16)
            lines.append(f"SAC {label:5s} sizes {hidden} batch {batch}, rig {'bfloat16' if bf16 else 'float32 '}: "
                         f"rig {ours:6.1f} updates/s, SB3 (float32) {theirs:6.1f} updates/s, "
                         f"ratio {ours / theirs:4.2f}x (target >= 1.3x)")
    lines += _navigation_lines()
    lines.append(_vae_line())
    lines += _epoch_share_lines()
    lines += _trial_lines(threads)
    return lines + _gpu_lines()


def _gpu_lines() -> list[str]:
    """The paper's sizes on the first GPU, when torch sees one."""
    if not torch.cuda.is_available():
        return [f"no GPU: torch {torch.__version__} sees no CUDA device; GPU figures skipped"]
    device = "cuda:0"
    lines = [f"GPU: {torch.cuda.get_device_name(device)}, torch {torch.__version__}"]
    for bf16 in (False, True):
        ours, theirs = _sac_rates((400, 300), 1024, 300, bf16, device)
        lines.append(f"SAC paper sizes (400, 300) batch 1024 on {device}, rig {'bfloat16' if bf16 else 'float32 '}: "
                     f"rig {ours:7.1f} updates/s, SB3 (float32) {theirs:7.1f} updates/s, ratio {ours / theirs:4.2f}x")
    lines.append(_vae_line(device, steps=300))
    return lines + _epoch_share_lines("paper", device, threads=4, envs=("nowall",), epochs=2)
