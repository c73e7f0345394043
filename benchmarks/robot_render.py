"""Throughput of the MuJoCo robot envs: 48x48 offscreen frames, physics substeps, env steps (one env)."""

from __future__ import annotations

import os
import time

import numpy as np

FRAMES = 3000
PHYSICS_STEPS = 30000
ENV_STEPS = 1500


def _rate(n: int, fn, repeats: int = 3) -> float:
    """Calls per second, the best of `repeats` runs of n // repeats (the machine may be shared)."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(n // repeats):
            fn()
        best = min(best, time.perf_counter() - start)
    return (n // repeats) / best


def run() -> list[str]:
    from rig.envs.robot import FRAME_SKIP, RobotEnv  # picks MUJOCO_GL before mujoco is imported

    import mujoco

    lines = [f"robot envs: MUJOCO_GL={os.environ.get('MUJOCO_GL', 'unset')}, mujoco {mujoco.__version__}"]
    for task in ("push", "multipush"):
        env = RobotEnv(task)
        env.reset(seed=0)
        for _ in range(50):  # warm-up: context, shader compilation
            env.render()
        fps = _rate(FRAMES, env.render)
        scratch = mujoco.MjData(env.model)
        env._place(env.model, scratch, env.hand_start, env.puck_starts)
        physics = _rate(PHYSICS_STEPS, lambda: mujoco.mj_step(env.model, scratch))
        rng = np.random.default_rng(0)
        actions = iter(rng.uniform(-1, 1, (ENV_STEPS, 3)).astype(np.float32))  # one per step
        steps = _rate(ENV_STEPS, lambda: env.step(next(actions)))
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
        env.close()
        lines.append(
            f"  {task:9s} render {fps:5.0f} frames/s (48x48)  physics {physics:6.0f} steps/s  "
            f"env {steps:5.0f} steps/s ({FRAME_SKIP} substeps + 1 frame each, {100 * share:.0f}% of it rendering)"
        )
    return lines


if __name__ == "__main__":
    print("\n".join(run()))
