"""Paper Fig. 6 (`fig:curriculum`): N_e, N_b and the eval image distance over a curriculum's epochs."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from harness.records import Catalog
from reports.common import (DISTANCE_LABEL, Band, BandFigure, MissingData, Panel, Source, band, by_method,
                            count_label, source, with_series)
from reports.markdown import Section, band_section, or_missing
from rig.envs import CURRICULA

REPRODUCES = "paper Fig. 6 (`fig:curriculum`), panels (a) navigation, ξ = 0.608, and (b) robot, ξ = 1"


@dataclass(frozen=True)
class CurriculumRuns:
    """A curriculum's confirmation runs: each method's band of N_e, N_b and image distance."""

    curriculum: str
    profile: str
    stages: tuple[tuple[int, str], ...]
    """(first epoch, env) of every stage"""
    n_e: dict[str, Band]
    """by method (N_e = N_θ under auto-tuning)"""
    n_b: dict[str, Band]
    distance: dict[str, Band]
    """the eval image distance, by method"""
    source: Source

    @property
    def switches(self) -> tuple[tuple[int, str], ...]:
        """The stages after the first: (epoch of the switch, the new env)."""
        return self.stages[1:]


def gather_curriculum(catalog: Catalog, profile: str, curriculum: str) -> CurriculumRuns:
    studies = catalog.harness_studies(profile, "confirm", True).get(curriculum)
    if not studies:
        raise MissingData(f"no confirmation study `{curriculum}-confirm-{profile}` in the DBs; run "
                          f"`rig-autotune confirm --env {curriculum} --profile {profile}` (its given values "
                          f"need no TPE study)")
    ref = studies[0]
    runs = with_series(ref.complete, ("env", "n_e", "n_b", "image_distance"))
    if not runs:
        raise MissingData(f"`{ref.name}` has no COMPLETE run yet")
    envs = runs[0].series["env"]
    stages = tuple((int(e), envs[i]) for i, e in enumerate(runs[0].series["epoch"]) if i == 0 or envs[i] != envs[i - 1])
    groups = by_method(runs)
    n_e, n_b, distance = ({m: band(m, rs, key) for m, rs in groups.items()} for key in ("n_e", "n_b", "image_distance"))
    return CurriculumRuns(curriculum, profile, stages, n_e, n_b, distance, source(profile, [ref]))


def figure(data: CurriculumRuns) -> BandFigure:
    """N_e (= N_θ under auto-tuning), N_b and the image distance, with the env switches marked."""
    panels = (Panel("N_e (= N_θ under auto-tuning)", count_label("env steps / epoch", data.profile),
                    tuple(data.n_e.values())),
              Panel("N_b", count_label("buffer capacity (transitions)", data.profile), tuple(data.n_b.values())),
              Panel("performance", DISTANCE_LABEL, tuple(data.distance.values())))
    return BandFigure(f"{data.curriculum}: " + " → ".join(f"{name} (epoch {e})" for e, name in data.stages),
                      panels, ncols=3, source=data.source, switches=data.switches)


def section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    return [s for curriculum in CURRICULA for s in or_missing(
        f"Curriculum: {curriculum} (E4)", REPRODUCES, lambda: _write(gather_curriculum(catalog, profile, curriculum), out))]


def _write(data: CurriculumRuns, out: Path) -> list[Section]:
    return [band_section(f"Curriculum: {data.curriculum} (E4)", REPRODUCES, figure(data), out,
                         f"curriculum-{data.curriculum}", " Dashed lines: the epochs at which the env switches "
                                                          "(unannounced).")]
