"""What a distance looks like (beyond the paper): per env, each confirmation method's final observations above their
goal images at its last epoch, the goal strip its run stored (rig.video), each episode's image distance under it. An
env with no confirmation study yet shows its sensitivity study's (E5) methods: the paper's counts and each limited
baseline."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib import pyplot as plt
from matplotlib.figure import Figure

from harness.records import Catalog
from reports.common import DISTANCE_UNITS, MissingData, Source, by_method, source
from reports.draw import finish
from reports.markdown import Section, image, missing, or_missing, provenance, save
from reports.style import label
from rig.conventions import IMAGE_SHAPE, image_distance
from rig.video import GAP, strip_images

TITLE = "Goal strips: {env} (beyond the paper)"
REPRODUCES = "no paper figure: what the comparison's image distances look like"


@dataclass(frozen=True)
class Strip:
    """One run's goal strip of its last epoch."""

    method: str
    seed: int
    epoch: int
    image: np.ndarray
    """the strip's RGB pixels: a column per evaluation episode, its final observation above its goal image"""
    distances: tuple[float, ...]
    """each episode's image distance, from the strip's pixels (a PNG: the run's own images); their mean is the
    run's image distance at that epoch. Runs of one seed saw the same goals, episode by episode."""


@dataclass(frozen=True)
class GoalStrips:
    env: str
    kind: str
    """the study's kind (KINDS)"""
    strips: tuple[Strip, ...]
    """one per method, in the paper's legend order"""
    source: Source


KINDS = ("confirm", "sensitivity")
"""the studies whose runs a strip is drawn from, the first an env has"""
SENSITIVITY_NOTE = " The env has no confirmation study yet: these are its sensitivity study's (E5) methods."


def _studies(catalog: Catalog, profile: str) -> dict:
    """Per env (the static ones, then the curricula), (kind, study) of its first study of KINDS at `profile`."""
    found = {}
    for curricula in (False, True):
        for kind in KINDS:
            for env, refs in catalog.harness_studies(profile, kind, curricula).items():
                found.setdefault(env, (kind, refs[0]))
    return found


def gather_goal_strips(catalog: Catalog, profile: str, env: str) -> GoalStrips:
    """From each method's lowest-seed COMPLETE run that stored a goal strip of its last epoch, in env's
    confirmation study, else its sensitivity study."""
    kind, ref = _studies(catalog, profile).get(env, (None, None))
    if ref is None:
        raise MissingData(f"no confirmation study `{env}-confirm-{profile}` in the DBs; run "
                          f"`rig-autotune confirm --env {env} --profile {profile}`")
    runs = tuple(r for r in ref.complete if r.series.get("epoch") and r.series["epoch"][-1] in r.goal_strips)
    if not runs:
        raise MissingData(f"missing: goal strips in `{ref.name}` (its runs predate them, or recorded none of their "
                          f"last epoch); a study run now stores them: `rig-autotune confirm --env {env} "
                          f"--profile {profile}` into a new --db")
    strips, notes = [], []
    for method, group in by_method(runs).items():
        run = min(group, key=lambda r: r.seed)
        epoch = run.series["epoch"][-1]
        try:
            pixels = ref.image(run.goal_strips[epoch])
        except ValueError as error:
            notes.append(f"{method}: {error}")
            continue
        finals, goals = strip_images(pixels, IMAGE_SHAPE[1])
        strips.append(Strip(method, run.seed, epoch, pixels, tuple(map(image_distance, finals, goals))))
    if not strips:
        raise MissingData("; ".join(notes))
    return GoalStrips(env, kind, tuple(strips), source(profile, [ref], notes))


def draw_goal_strips(data: GoalStrips) -> Figure:
    """A row per method: the strip, each episode's distance under its column."""
    side = IMAGE_SHAPE[1]
    height, width, _ = data.strips[0].image.shape
    inch = 1.0 / side  # an image an inch wide
    fig, axes = plt.subplots(len(data.strips), 1, squeeze=False,
                             figsize=(max(6.0, width * inch + 1.5), (height * inch + 0.9) * len(data.strips) + 1.0))
    for ax, strip in zip(axes.flat, data.strips):
        ax.imshow(strip.image, interpolation="nearest")
        ax.set_xticks([side / 2 + i * (side + GAP) for i in range(len(strip.distances))],
                      [f"{d:.1f}" for d in strip.distances], fontsize=8)
        ax.set_yticks([side / 2, side * 1.5 + GAP], ["final", "goal"], fontsize=8)
        ax.tick_params(length=0)
        ax.set_title(f"{label(strip.method)} (seed {strip.seed}, epoch {strip.epoch})", fontsize=9)
        ax.set_xlabel("image distance", fontsize=8)
    finish(fig, f"{data.env}: each evaluation episode's final observation above its goal image, and its image "
                f"distance", [], [])
    return fig


def section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    envs = tuple(_studies(catalog, profile))
    if not envs:
        return [missing(TITLE.format(env="the confirmation studies"), REPRODUCES, MissingData(
            f"no confirmation study (`<env>-confirm-{profile}`) in the DBs; run "
            f"`rig-autotune confirm --env ENV --profile {profile}`"))]
    return [s for env in envs for s in or_missing(TITLE.format(env=env), REPRODUCES,
                                                  lambda: _write(gather_goal_strips(catalog, profile, env), out))]


def _write(data: GoalStrips, out: Path) -> list[Section]:
    title = TITLE.format(env=data.env)
    files = save(draw_goal_strips(data), out, f"goals-{data.env}")
    runs = ["; ".join(f"{label(s.method)} (seed {s.seed})" for s in data.strips)
            + " (one run per method, its lowest seed)"]
    note = SENSITIVITY_NOTE if data.kind == "sensitivity" else ""
    text = (f"Reproduces {REPRODUCES}. Each method's run at its last epoch: every evaluation episode's final "
            f"observation above its goal image, and under them the episode's image distance ({DISTANCE_UNITS}); the "
            f"run's recorded distance is their mean. Runs of one seed see the same goals, so the methods' columns "
            f"compare episode by episode.{note}\n\n{provenance(data.source, runs)}\n\n{image(files, title)}")
    return [Section(title, text, files)]
