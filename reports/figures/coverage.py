"""Paper Fig. 5 (`fig:coverage_traj`): each method's eval trajectories at two epochs, one figure per env."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib import pyplot as plt
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from harness.records import Catalog, env_kind
from reports.common import MissingData, Source, by_method, source
from reports.draw import finish, grid
from reports.markdown import Section, image, or_missing, provenance, save
from reports.style import label
from rig.envs import CURRICULA

REPRODUCES = "paper Fig. 5 (`fig:coverage_traj`), which shows push"
COVERAGE_FRACTIONS = (0.4, 0.8)
"""the paper's coverage epochs, 20 and 40 of 50, as fractions of a run"""


@dataclass(frozen=True)
class Paths:
    """One method's evaluation trajectories at one epoch (one run)."""

    method: str
    epoch: int
    seed: int
    positions: np.ndarray
    """(episodes, steps, 2) xy"""
    goals: np.ndarray
    """(episodes, 2) goal xy"""


@dataclass(frozen=True)
class CoverageFigure:
    env: str
    epochs: tuple[int, ...]
    cells: tuple[Paths, ...]
    """row-major: one row per epoch, one column per method"""
    methods: tuple[str, ...]
    robot: bool
    """end-effector positions in metres (robot) or the point's (navigation)"""
    source: Source


def coverage_epochs(epochs: int) -> tuple[int, ...]:
    """The paper's epochs 20 and 40 of 50, scaled to a run of `epochs` (0-based, distinct)."""
    return tuple(sorted({min(epochs - 1, round(f * epochs)) for f in COVERAGE_FRACTIONS}))


def gather_coverage(catalog: Catalog, profile: str, env: str) -> CoverageFigure:
    """From each method's lowest-seed run."""
    studies = catalog.harness_studies(profile, "confirm", env in CURRICULA).get(env)
    if not studies:
        raise MissingData(f"no confirmation study `{env}-confirm-{profile}` in the DBs; "
                          f"run `rig-autotune confirm --env {env} --profile {profile}`")
    ref = studies[0]
    runs = [r for r in ref.complete if r.trajectories_artifact]
    if not runs:
        raise MissingData(f"`{ref.name}` has no COMPLETE run with a trajectories artifact")
    first = {m: min(rs, key=lambda r: r.seed) for m, rs in by_method(tuple(runs)).items()}
    arrays, notes = {}, []
    for method, run in first.items():
        try:
            arrays[method] = (run, ref.trajectories(run.trajectories_artifact))
        except ValueError as error:
            notes.append(f"{method}: {error}")
    if not arrays:
        raise MissingData("; ".join(notes))
    epochs = coverage_epochs(min(len(a["epoch"]) for _, a in arrays.values()))
    # drawn in the x, y plane, whatever the dimension of a user env's positions
    cells = tuple(Paths(m, e, run.seed, a["positions"][e][..., :2], a["goal_positions"][e][..., :2])
                  for e in epochs for m, (run, a) in arrays.items())
    return CoverageFigure(env, epochs, cells, tuple(arrays), env_kind(env) == "robot", source(profile, [ref], notes))


def coverage_envs(catalog: Catalog, profile: str) -> tuple[str, ...]:
    """The static envs with a confirmation study at `profile`, push (the paper's) first."""
    return tuple(catalog.harness_studies(profile, "confirm", False))


def draw_coverage(data: CoverageFigure) -> Figure:
    """Rows: epochs; columns: methods. Each eval episode in its own colour, its goal a cross of that colour."""
    fig, axes = grid(len(data.cells), len(data.methods), panel_size=(3.4, 3.6))
    everything = np.concatenate([np.concatenate([c.positions.reshape(-1, 2), c.goals]) for c in data.cells])
    low, high = everything.min(axis=0), everything.max(axis=0)
    margin = 0.05 * max(high - low) + 1e-9
    colors = plt.get_cmap("tab10")
    unit = " (m)" if data.robot else ""
    for ax, cell in zip(axes, data.cells):
        for i, (path, goal) in enumerate(zip(cell.positions, cell.goals)):
            c = colors(i % 10)
            ax.plot(path[:, 0], path[:, 1], color=c, lw=1.2)
            ax.plot(*path[0], "o", color=c, ms=4)
            ax.plot(*goal, "x", color=c, ms=8, mew=2)
        ax.set_xlim(low[0] - margin, high[0] + margin)
        ax.set_ylim(low[1] - margin, high[1] + margin)
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(f"{label(cell.method)}\nepoch {cell.epoch} (seed {cell.seed})", fontsize=9)
        ax.set_xlabel(f"x{unit}")
        ax.set_ylabel(f"y{unit}")
    what = "end-effector" if data.robot else "point"
    proxies = [Line2D([], [], color="0.3", lw=1.2), Line2D([], [], color="0.3", marker="o", ls="", ms=4),
               Line2D([], [], color="0.3", marker="x", ls="", ms=8, mew=2)]
    finish(fig, f"{data.env}: {what} xy of the evaluation episodes at epochs {' and '.join(map(str, data.epochs))} "
                f"(one colour per episode)", proxies, ["trajectory", "start", "goal of the same colour's episode"])
    return fig


def section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    """One section per static env with a confirmation study, and push's note where it has none."""
    envs = coverage_envs(catalog, profile)
    if "push" not in envs:
        envs = ("push", *envs)  # the paper's env: its absence gets a note
    return [s for env in envs for s in or_missing(f"Coverage: {env} (E3)", REPRODUCES,
                                                  lambda: _write(gather_coverage(catalog, profile, env), out))]


def _write(data: CoverageFigure, out: Path) -> list[Section]:
    title = f"Coverage: {data.env} (E3)"
    files = save(draw_coverage(data), out, f"coverage-{data.env}")
    runs = ["; ".join(f"{label(c.method)} (seed {c.seed})" for c in data.cells[:len(data.methods)])
            + " (one run per method, its lowest seed)"]
    return [Section(title, f"Reproduces {REPRODUCES}. Epochs {', '.join(map(str, data.epochs))} are the "
                           f"paper's 20 and 40 of 50, scaled to the run's length.\n\n"
                           f"{provenance(data.source, runs)}\n\n{image(files, title)}", files)]
