"""Montages of 16 goal images (resets at seeds 0-15) of each robot env, as a person would see the VAE's.

Each 48x48 image is at the default camera, scaled up 6x (nearest pixel).

    .venv/bin/python scripts/robot_goal_montage.py [--out results]   # results/robot-goals-<task>.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from rig.envs.robot import TASKS, RobotEnv

SCALE = 6
GAP = 4  # white pixels between images


def montage(task: str, count: int = 16) -> np.ndarray:
    """A 4-wide grid of the goal images of resets at seeds 0..count-1."""
    env = RobotEnv(task)
    images = [env.reset(seed=seed)[1]["goal_image"] for seed in range(count)]
    env.close()
    size = images[0].shape[0] * SCALE
    columns = 4
    rows = -(-count // columns)
    grid = np.full((rows * (size + GAP) - GAP, columns * (size + GAP) - GAP, 3), 255, np.uint8)
    for i, image in enumerate(images):
        row, column = divmod(i, columns)
        grid[row * (size + GAP):row * (size + GAP) + size, column * (size + GAP):column * (size + GAP) + size] = (
            np.kron(image, np.ones((SCALE, SCALE, 1), np.uint8)))
    return grid


def main() -> None:
    import matplotlib.pyplot as plt

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent.parent / "results")
    out = parser.parse_args().out
    out.mkdir(parents=True, exist_ok=True)
    for task in TASKS:
        path = out / f"robot-goals-{task}.png"
        plt.imsave(path, montage(task))
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
