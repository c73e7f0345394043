"""Throughput of the trainer's parts, side by side in one run. Every rate is per second of this thread's CPU
time, the best of rounds that alternate the two sides, so that a shared machine slows neither side more.

- SAC gradient updates per second (replay sampling included on both sides) against
  Stable-Baselines3's SAC with the same network sizes, batch size and thread count.
- Navigation frames per second, one env stepping and batched rendering.
- VAE training steps per second and encoded images per second, the faster path against the earlier one.
- The share of one quick-profile epoch's time spent in each phase.
- The CPU seconds of one quick trial that pretrains its VAE and of one that finds it in the cache, with the
  faster VAE and with the earlier path, each in a process of its own (benchmarks.trial).
- With a GPU: SAC at the paper's sizes against SB3 on the same GPU, VAE steps/s and one paper-profile
  epoch's phases there (benchmarks.gpu_check measures more, for the issue's closing note).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator

import numpy as np
import torch

from benchmarks.robot_render import _rate

ROUNDS = 7
"""alternating rounds of each side-by-side rate; the best round counts"""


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


def side_by_side(sides: dict[str, Callable[[], None]], calls: int, device: str = "cpu",
                 rounds: int = ROUNDS) -> dict[str, float]:
    """Calls per second of each side, the best of `rounds` rounds that take the sides in turn; on the CPU per
    second of this thread's CPU time, on CUDA of wall time until the queued work has run."""
    clock = time.perf_counter if device.startswith("cuda") else time.thread_time
    best = dict.fromkeys(sides, float("inf"))
    for name, fn in sides.items():  # warm-up
        fn()
    for _ in range(rounds):
        for name, fn in sides.items():
            start = clock()
            for _ in range(calls):
                fn()
            if device.startswith("cuda"):
                torch.cuda.synchronize(device)
            best[name] = min(best[name], clock() - start)
    return {name: calls / seconds for name, seconds in best.items()}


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
    sides = {"rig": lambda: ours.update(buffer.sample(batch_size, 0.2, 0.5))}
    if sb3:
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
        sides["sb3"] = lambda: theirs.train(gradient_steps=1, batch_size=batch_size)
    rates = side_by_side(sides, max(1, updates // ROUNDS), device)
    return rates["rig"], rates.get("sb3", float("nan"))


QUICK_SAC = ("quick", (128, 128), 256)
PAPER_SAC = ("paper", (400, 300), 1024)
"""(label, hidden sizes, batch size) of SAC at a profile"""


def sac_lines(*sizes: tuple[str, tuple[int, ...], int], bf16: tuple[bool, ...] = (False, True)) -> Iterator[str]:
    for label, hidden, batch in sizes:
        for half in bf16:
            ours, theirs = _sac_rates(hidden, batch, 300 if label == "quick" else 100, half)
            yield (f"SAC {label:5s} sizes {hidden} batch {batch}, rig {'bfloat16' if half else 'float32 '}: "
                   f"rig {ours:6.1f} updates/s, SB3 (float32) {theirs:6.1f} updates/s, "
                   f"ratio {ours / theirs:4.2f}x (target >= 1.3x at quick sizes in float32)")


def navigation_lines() -> Iterator[str]:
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
    yield f"navigation: {single:7.0f} env steps/s (one env, multiwall), {batched:7.0f} frames/s batched (1024 a call)"


def vae_lines(device: str = "cpu", steps: int = 35) -> Iterator[str]:
    """Training steps/s at batch 128 on a batch already where the buffer keeps it (train_step waits for its loss)
    and encoded images/s (every stored frame is re-encoded each epoch), the faster path against the earlier one
    with the same weights."""
    from rig.vae import ConvVAE, VAETrainer

    torch.manual_seed(0)
    earlier, fast = ConvVAE(4, fast=False).to(device), ConvVAE(4).to(device)
    fast.load_state_dict(earlier.state_dict())
    frames = torch.from_numpy(np.random.default_rng(0).integers(0, 256, (2048, 48, 48, 3), dtype=np.uint8)).to(device)
    trainers = {"earlier": VAETrainer(earlier, beta=20.0, lr=1e-3), "fast": VAETrainer(fast, beta=20.0, lr=1e-3)}
    rates = side_by_side({name: lambda t=t: t.train_step(frames[:128]) for name, t in trainers.items()},
                         steps // ROUNDS, device)
    yield (f"VAE on {device}: {rates['fast']:6.1f} training steps/s at batch 128 ({rates['fast'] * 128:6.0f} images/s), "
           f"earlier path {rates['earlier']:6.1f}: {rates['fast'] / rates['earlier']:4.2f}x (target >= 2x)")
    encode = side_by_side({"earlier": lambda: earlier.encode_mean(frames), "fast": lambda: fast.encode_mean(frames)}, 2,
                          device)
    yield (f"VAE on {device}: {2048 * encode['fast']:6.0f} images/s encoded (z = mu, as every epoch re-encodes the "
           f"buffer), earlier path {2048 * encode['earlier']:6.0f}: {encode['fast'] / encode['earlier']:4.2f}x")


def epoch_share_lines(profile: str = "quick", device: str = "cpu", threads: int = 1,
                      envs: tuple[str, ...] = ("nowall", "push"), epochs: int = 3) -> Iterator[str]:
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
            yield line
    finally:
        RobotEnv._render_data = original


def _trial(cache: str, *flags: str) -> dict:
    """benchmarks.trial's numbers, from a process of its own; --earlier with glibc's allocator as it comes."""
    from rig.memory import MALLOC_VAR

    env = {**os.environ, **({MALLOC_VAR: "default"} if "--earlier" in flags else {})}
    out = subprocess.run([sys.executable, "-m", "benchmarks.trial", "--cache", cache, *flags], env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def trial_lines() -> Iterator[str]:
    """CPU seconds of one quick trial (nowall, fixed mode at quick's reference counts) that pretrains its VAE and
    of the same trial from the pretrained-VAE cache, with the faster VAE and with the earlier path; the earlier
    quick profile's trial (quick-v2), which the proportional quick's cost is held to; and, where the CPU computes
    bfloat16 natively, with the VAE in bfloat16 (SAC's bfloat16 is slower at quick's sizes)."""
    from rig import precision

    with tempfile.TemporaryDirectory() as cache:
        runs = {"earlier": _trial(cache, "--earlier")}
        yield (f"quick trial, earlier VAE path (nowall, fixed, N_e = N_theta = 150, N_b = 15,000, 50 epochs): "
               f"{runs['earlier']['pretraining_cpu_s']:5.1f} CPU-s pretraining its VAE, "
               f"{runs['earlier']['cached_cpu_s']:5.1f} from the cache")
        runs["fast"] = _trial(cache)
        fast, earlier = runs["fast"], runs["earlier"]
        phases = ", ".join(f"{name} {seconds:.1f} s" for name, seconds in fast["phases_s"].items())
        yield (f"quick trial, faster VAE: {fast['pretraining_cpu_s']:5.1f} CPU-s pretraining its VAE "
               f"(L {fast['neg_elbo']:,.0f}, earlier path {earlier['neg_elbo']:,.0f}), {fast['cached_cpu_s']:5.1f} "
               f"from the cache: {fast['cached_cpu_s'] / earlier['cached_cpu_s']:.2f}x the earlier (target <= 0.6x), "
               f"pretraining {fast['pretraining_cpu_s'] / earlier['pretraining_cpu_s']:.2f}x; epochs' wall: {phases}; "
               f"image distance over the last 3 epochs {fast['final_distance']:.2f} vs {earlier['final_distance']:.2f}")
        v2 = _trial(cache, "--profile", "quick-v2")  # the same pretraining: the cache serves it
        yield (f"quick-v2 trial (the earlier quick: N_e = N_theta = 300, N_b = 30,000, 15 epochs), faster VAE: "
               f"{v2['cached_cpu_s']:5.1f} CPU-s from the cache; quick in proportion costs "
               f"{fast['cached_cpu_s'] / v2['cached_cpu_s']:.2f}x as much (target <= 1.5x); image distance over the "
               f"last 3 epochs {fast['final_distance']:.2f} vs {v2['final_distance']:.2f}")
        if not precision.native("cpu"):
            yield "quick trial in bfloat16: skipped, this CPU has no AMX or AVX-512 BF16 (it would only be slower)"
            return
        bf16 = _trial(cache, "--bf16")
        yield (f"quick trial with the VAE in bfloat16 (pretraining it): {bf16['pretraining_cpu_s']:5.1f} CPU-s against "
               f"float32's {fast['pretraining_cpu_s']:5.1f} ({fast['pretraining_cpu_s'] / bf16['pretraining_cpu_s']:.2f}x); "
               f"pretrained L {bf16['neg_elbo']:,.0f} vs {fast['neg_elbo']:,.0f}, image distance over the last 3 "
               f"epochs {bf16['final_distance']:.2f} vs {fast['final_distance']:.2f} (one seed: training in bfloat16 "
               f"takes another path)")


def gpu_lines() -> Iterator[str]:
    """The paper's sizes on the first GPU, when torch sees one."""
    if not torch.cuda.is_available():
        yield f"no GPU: torch {torch.__version__} sees no CUDA device; GPU figures skipped"
        return
    device = "cuda:0"
    yield f"GPU: {torch.cuda.get_device_name(device)}, torch {torch.__version__}"
    for bf16 in (False, True):
        ours, theirs = _sac_rates((400, 300), 1024, 300, bf16, device)
        yield (f"SAC paper sizes (400, 300) batch 1024 on {device}, rig {'bfloat16' if bf16 else 'float32 '}: "
               f"rig {ours:7.1f} updates/s, SB3 (float32) {theirs:7.1f} updates/s, ratio {ours / theirs:4.2f}x")
    yield from vae_lines(device, steps=300)
    yield from epoch_share_lines("paper", device, threads=4, envs=("nowall",), epochs=2)
