"""Throughput of the MuJoCo robot envs (one env): 48x48 offscreen frames, physics substeps, env steps
(FRAME_SKIP substeps, the arm's pose and one frame each) per second and per CPU-second, where a step's CPU
time goes, and the same steps with the arm not drawn. Wall-clock rates fall with the machine's load; the
per-CPU-second rate is what one free core gives."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator

import numpy as np

from rig.device import cpu_name

FRAMES = 3000
PHYSICS_STEPS = 30000
ENV_STEPS = 1500
TARGET = 800  # steps+frames a second on any 2-core machine (issue 22)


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




def _step_rate(env, rng, clock=time.perf_counter) -> float:
    actions = iter(rng.uniform(-1, 1, (ENV_STEPS, 3)).astype(np.float32))  # one per step
    return _rate(ENV_STEPS, lambda: env.step(next(actions)), clock=clock)


def _timed(fn, total: list[float]):
    """fn, adding the CPU time of each call to total[0]."""

    def timed(*args, **kwargs):
        start = time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            total[0] += time.process_time() - start

    return timed


def _step_parts(env, rng) -> tuple[float, float, float]:
    """CPU microseconds of a step, and of its frame and its arm pose within it, timed inside the same steps."""
    rendering, posing = [0.0], [0.0]
    env._render_data, env.arm.pose = _timed(env._render_data, rendering), _timed(env.arm.pose, posing)
    steps = ENV_STEPS // 3
    start = time.process_time()
    for action in rng.uniform(-1, 1, (steps, 3)):
        env.step(action)
    total = time.process_time() - start
    del env._render_data, env.arm.pose  # the instance attributes go; the methods are back
    return 1e6 * total / steps, 1e6 * rendering[0] / steps, 1e6 * posing[0] / steps


def run() -> Iterator[str]:
    from rig.envs.robot import FRAME_SKIP, RobotEnv  # picks MUJOCO_GL before mujoco is imported

    import mujoco

    yield (f"robot envs: MUJOCO_GL={os.environ.get('MUJOCO_GL', 'unset')}, mujoco {mujoco.__version__}, "
           f"{os.cpu_count()} x {cpu_name()}, load {os.getloadavg()[0]:.1f}")
    slowest = float("inf")
    for task in ("reach", "push", "multipush"):
        env = RobotEnv(task)
        env.reset(seed=0)
        for _ in range(50):  # warm-up: context, shader compilation
            env.render()
        fps = _rate(FRAMES, env.render)
        scratch = mujoco.MjData(env.model)
        env._place(scratch, env.hand_start, env.puck_starts)
        physics = _rate(PHYSICS_STEPS, lambda: mujoco.mj_step(env.model, scratch))
        cpu_physics = _rate(PHYSICS_STEPS, lambda: mujoco.mj_step(env.model, scratch), clock=time.process_time)
        rng = np.random.default_rng(0)
        steps = _step_rate(env, rng)
        cpu_steps = _step_rate(env, rng, clock=time.process_time)
        slowest = min(slowest, cpu_steps)
        step_us, frame_us, pose_us = _step_parts(env, rng)
        # What drawing the arm costs: its geoms moved to group 3, which the renderer skips.
        arm = env.model.geom_group == 1
        env.model.geom_group[arm] = 3
        bare = _step_rate(env, rng)
        env.model.geom_group[arm] = 1
        env.close()
        yield (
            f"  {task:9s} render {fps:5.0f} frames/s (48x48)  physics {physics:6.0f} steps/s  "
            f"env {steps:5.0f} steps+frames/s ({cpu_steps:5.0f} per CPU-second; {FRAME_SKIP} substeps + arm pose "
            f"+ 1 frame each, {100 * frame_us / step_us:.0f}% of it rendering; {bare:5.0f} with the arm not drawn)"
        )
        substeps_us = 1e6 * FRAME_SKIP / cpu_physics
        yield (
            f"  {'':9s} a step's CPU time: {step_us:3.0f} us = frame {frame_us:3.0f} + arm pose {pose_us:3.0f} "
            f"+ physics and Python {step_us - frame_us - pose_us:3.0f} ({FRAME_SKIP} substeps alone: {substeps_us:3.0f})"
        )
    yield (f"  robot steps+frames per CPU-second, the slowest task: {slowest:.0f} "
           f"({'at least' if slowest >= TARGET else 'below'} the target of {TARGET} a second)")


if __name__ == "__main__":
    for line in run():
        print(line, flush=True)
