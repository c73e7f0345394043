"""Throughput of the MuJoCo robot envs (one env): 48x48 offscreen frames, physics substeps, env steps
(FRAME_SKIP substeps, the arm's pose and one frame each), and the same steps with the arm not drawn."""

from __future__ import annotations

import os
import platform
import time

import numpy as np

FRAMES = 3000
PHYSICS_STEPS = 30000
ENV_STEPS = 1500


def _rate(n: int, fn, repeats: int = 3, clock=time.perf_counter) -> float:
    """Calls per second, the best of `repeats` runs of n // repeats (the machine may be shared); with
    clock=time.process_time, per second of this process's CPU time (Mesa renders in this thread)."""
    best = float("inf")
    for _ in range(repeats):
        start = clock()
        for _ in range(n // repeats):
            fn()
        best = min(best, clock() - start)
    return (n // repeats) / best


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo") as info:
            return next(line.split(":", 1)[1].strip() for line in info if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or "unknown CPU"


def _step_rate(env, rng, clock=time.perf_counter) -> float:
    actions = iter(rng.uniform(-1, 1, (ENV_STEPS, 3)).astype(np.float32))  # one per step
    return _rate(ENV_STEPS, lambda: env.step(next(actions)), clock=clock)


def run() -> list[str]:
    from rig.envs.robot import FRAME_SKIP, RobotEnv  # picks MUJOCO_GL before mujoco is imported

    import mujoco

    lines = [f"robot envs: MUJOCO_GL={os.environ.get('MUJOCO_GL', 'unset')}, mujoco {mujoco.__version__}, "
             f"{os.cpu_count()} x {_cpu()}"]
    for task in ("reach", "push", "multipush"):
        env = RobotEnv(task)
        env.reset(seed=0)
        for _ in range(50):  # warm-up: context, shader compilation
            env.render()
        fps = _rate(FRAMES, env.render)
        scratch = mujoco.MjData(env.model)
        env._place(scratch, env.hand_start, env.puck_starts)
        physics = _rate(PHYSICS_STEPS, lambda: mujoco.mj_step(env.model, scratch))
        rng = np.random.default_rng(0)
        steps = _step_rate(env, rng)
        cpu_steps = _step_rate(env, rng, clock=time.process_time)
        # The share of env.step spent rendering, timed inside the same steps.
        render, rendering = env._render_data, [0.0]

        def timed(data):
            start = time.perf_counter()
            frame = render(data)
            rendering[0] += time.perf_counter() - start
            return frame

        env._render_data = timed
        start = time.perf_counter()
        for action in rng.uniform(-1, 1, (ENV_STEPS // 3, 3)):
            env.step(action)
        share = rendering[0] / (time.perf_counter() - start)
        env._render_data = render
        # What drawing the arm costs: its geoms moved to group 3, which the renderer skips.
        arm = env.model.geom_group == 1
        env.model.geom_group[arm] = 3
        bare = _step_rate(env, rng)
        env.model.geom_group[arm] = 1
        env.close()
        lines.append(
            f"  {task:9s} render {fps:5.0f} frames/s (48x48)  physics {physics:6.0f} steps/s  "
            f"env {steps:5.0f} steps+frames/s ({cpu_steps:5.0f} per CPU-second; {FRAME_SKIP} substeps + arm pose "
            f"+ 1 frame each, {100 * share:.0f}% of it rendering; {bare:5.0f} with the arm not drawn)"
        )
    return lines


if __name__ == "__main__":
    print("\n".join(run()))
