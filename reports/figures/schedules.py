"""PBT's schedules of counts beside auto-tuning's (beyond the paper): the counts PBT's members used over the epochs
(exploit and explore change them) beside the ones auto-tuning's confirmation runs used (the rule changes them)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from harness.definition import GIVEN, OPTUNA_BEST, PBT_METHOD
from harness.records import Catalog
from reports.common import COUNT_SERIES, Band, MissingData, Source, band, count_label, source, with_series
from reports.draw import entry, finish, grid, plot_band
from reports.markdown import Section, image, or_missing, provenance, save
from reports.style import color, label

TITLE = "PBT's schedules of counts beside auto-tuning's (beyond the paper)"
REPRODUCES = "no paper figure: population-based training over N_e, N_b, N_θ is this project's third method"


@dataclass(frozen=True)
class SchedulePanel:
    """One count over the epochs: PBT's members one line each, beside auto-tuning's mean +- std."""

    title: str
    ylabel: str
    members: tuple[tuple[tuple[int, ...], tuple[float, ...]], ...]
    """(epochs, counts) of each PBT member's final lineage"""
    autotune: Band | None
    """the auto-tuning confirmation runs' band, or None without them"""


@dataclass(frozen=True)
class ScheduleFigure:
    title: str
    panels: tuple[SchedulePanel, ...]
    source: Source


def gather_schedules(catalog: Catalog, profile: str) -> ScheduleFigure:
    """One row of three panels per env."""
    studies = catalog.harness_studies(profile, "pbt", False)
    keys = tuple(k for k, _, _ in COUNT_SERIES)
    panels, refs, notes = [], [], []
    for env, pbt_refs in studies.items():
        members = with_series(pbt_refs[0].complete, keys)
        if not members:
            notes.append(f"{env}: `{pbt_refs[0].name}` has no COMPLETE member yet")
            continue
        refs.append(pbt_refs[0])
        confirm = catalog.harness_studies(profile, "confirm", False).get(env, ())[:1]
        refs += confirm
        autotune = [r for r in with_series(confirm[0].complete, keys) if r.method in
                    (OPTUNA_BEST["autotune"], GIVEN["autotune"])] if confirm else []
        if not autotune:
            notes.append(f"{env}: no auto-tuning confirmation run to draw beside PBT")
        for key, name, ylabel in COUNT_SERIES:
            panels.append(SchedulePanel(
                f"{env}: {name}", count_label(ylabel, profile),
                tuple((tuple(map(int, m.series["epoch"])), tuple(map(float, m.series[key]))) for m in members),
                band(autotune[0].method, autotune, key) if autotune else None))
    if not panels:
        raise MissingData(f"no PBT study (`<env>-pbt-{profile}`) with a COMPLETE member in the DBs; "
                          f"run `rig-autotune pbt --env ENV --profile {profile}`" + (f" ({'; '.join(notes)})" if notes else ""))
    return ScheduleFigure(f"Counts per epoch at profile {profile}: PBT's members (one line each, its final lineage) "
                          f"beside auto-tuning's (mean ± std)", tuple(panels), source(profile, refs, notes))


def draw_schedules(data: ScheduleFigure) -> Figure:
    """Each PBT member's counts as a thin step line (a count holds for a whole epoch), auto-tuning's as a band."""
    fig, axes = grid(len(data.panels), 3)
    handles: dict[str, Line2D] = {}
    for ax, panel in zip(axes, data.panels):
        for x, counts in panel.members:
            (line,) = ax.step(x, counts, where="mid", color=color(PBT_METHOD), lw=0.9, alpha=0.6)
            handles.setdefault(f"{label(PBT_METHOD)} (n={len(panel.members)} members)", line)
        if panel.autotune is not None:
            handles.setdefault(entry(panel.autotune), plot_band(ax, panel.autotune, log=True))
        ax.set_yscale("log")
        ax.set_title(panel.title, fontsize=10)
        ax.set_xlabel("epoch")
        ax.set_ylabel(panel.ylabel, fontsize=9)
        ax.grid(alpha=0.3)
        ax.xaxis.get_major_locator().set_params(integer=True)
    finish(fig, data.title, list(handles.values()), list(handles))
    return fig


def section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    return or_missing(TITLE, REPRODUCES, lambda: _write(gather_schedules(catalog, profile), out))


def _write(data: ScheduleFigure, out: Path) -> list[Section]:
    files = save(draw_schedules(data), out, "schedules")
    text = (f"Reproduces {REPRODUCES}. Each member's line is its final lineage: exploit copies a better member's "
            f"state and history, explore scales its counts by 0.8 or 1.2 or draws them afresh.\n\n"
            f"{provenance(data.source, [])}\n\n{image(files, TITLE)}")
    return [Section(TITLE, text, files)]
