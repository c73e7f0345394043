"""Paper Fig. 3 (`fig:explain_elbo_on_RIG`), its simulated panels: the test -β-ELBO on reach goal images over the
VAE's epochs, one curve per camera elevation and per workspace size."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from harness.records import ROBOT_VARIABLES, Catalog, Run
from reports.common import Band, BandFigure, MissingData, Panel, Source, band, source, with_series
from reports.figures.elbo_classes import ELBO_UNITS
from reports.markdown import Section, band_section, or_missing
from reports.style import label

TITLE = "ELBO against diversity: reach (E1)"
REPRODUCES = ("paper Fig. 3 (`fig:explain_elbo_on_RIG`), panels (a) Sim:Angles and (b) Sim:Workspace "
              "(panel (c) is the real robot)")
PANELS = {"camera_elevation": "Sim: camera angles", "workspace_scale": "Sim: workspace"}
"""the paper's panel title of each E1 robot variable"""


@dataclass(frozen=True)
class RobotConditions:
    """E1's robot studies: per variable, a band of the test −β-ELBO per value, in the order of the values."""

    conditions: dict[str, tuple[Band, ...]]
    """by variable (ROBOT_VARIABLES), those with a COMPLETE run"""
    title: str
    source: Source


def robot_key(variable: str, value: float) -> str:
    return {"camera_elevation": f"elevation {value:g}°", "workspace_scale": f"workspace ×{value:g}"}[variable]


def gather_elbo_robot(catalog: Catalog, profile: str) -> RobotConditions:
    conditions, refs, notes = {}, [], []
    found = {ref.elbo["variable"]: ref for ref in catalog.elbo_studies(profile, "robot")}
    for variable in ROBOT_VARIABLES:
        ref = found.get(variable)
        runs = with_series(ref.complete, ("neg_elbo",)) if ref else ()
        if not runs:
            notes.append(f"no COMPLETE run of reach with varied {variable} at profile {profile}")
            continue
        refs.append(ref)
        groups: dict[str, list[Run]] = {}
        for run in sorted(runs, key=lambda r: r.params[variable]):
            groups.setdefault(robot_key(variable, run.params[variable]), []).append(run)
        conditions[variable] = tuple(band(k, rs, "neg_elbo") for k, rs in groups.items())
    if not conditions:
        raise MissingData(f"no E1 robot study with a COMPLETE trial at profile {profile}; "
                          f"run `make elbo-diversity PROFILE={profile}`")
    attrs = refs[0].elbo
    return RobotConditions(conditions, f"reach goal images: {attrs['images']} per condition (90/10 split), "
                                       f"β={attrs['beta']:g}, z={attrs['latent_dim']}", source(profile, refs, notes))


def figure(data: RobotConditions) -> BandFigure:
    # log: the first epochs are ten times the converged values
    panels = tuple(Panel(PANELS[variable], f"test −β-ELBO\n({ELBO_UNITS})", bands, log=True)
                   for variable, bands in data.conditions.items())
    return BandFigure(data.title, panels, ncols=len(panels), source=data.source, xlabel="VAE epoch")


def robot_markdown(data: RobotConditions) -> str:
    lines = ["| condition | runs | test −β-ELBO after the last epoch |", "| --- | ---: | ---: |"]
    lines += [f"| {label(b.key)} | {b.runs} | {b.mean[-1]:.1f} ± {b.std[-1]:.1f} |"
              for bands in data.conditions.values() for b in bands]
    return "\n".join(lines)


def section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    return or_missing(TITLE, REPRODUCES, lambda: _write(gather_elbo_robot(catalog, profile), out))


def _write(data: RobotConditions, out: Path) -> list[Section]:
    drawn = band_section(TITLE, REPRODUCES, figure(data), out, "elbo-robot",
                         " Test −β-ELBO of the VAE on held-out goal images after each epoch.")
    return [Section(TITLE, f"{drawn.text}\n\n{robot_markdown(data)}", drawn.files)]
