"""Pareto fronts of image distance and cost (beyond the paper): each env's multi-objective TPE studies, fixed counts
and auto-tuning, with the confirmation methods' mean distance and cost as points."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from harness.choices import OBJECTIVES
from harness.definition import TPE_METHODS, count_scale
from harness.records import Catalog, Stat
from reports.common import DISTANCE_UNITS, MissingData, Source, by_method, confirm_runs, source
from reports.draw import finish, grid
from reports.markdown import Section, image, mean_std, or_missing, provenance, save
from reports.style import color, label

TITLE = "Pareto fronts of image distance and cost (beyond the paper)"
REPRODUCES = "no paper figure; multi-objective TPE, beyond the paper"


@dataclass(frozen=True)
class Point:
    """A COMPLETE trial of a multi-objective study, in objective space."""

    number: int
    distance: float
    """its first value: the final image distance"""
    cost: float
    """its second value: the cost objective, in that objective's units"""
    params: Mapping


@dataclass(frozen=True)
class Front:
    """One multi-objective study's trials and their Pareto front."""

    key: str
    """the method of its trials (tpe-fixed, tpe-autotune); reports.style labels and colours it"""
    study: str
    budget: int
    trials: tuple[Point, ...]
    """every COMPLETE trial, by number"""
    front: tuple[Point, ...]
    """the non-dominated trials, by cost"""


@dataclass(frozen=True)
class Marker:
    """A confirmation method's mean and std over its runs, in the same objective space."""

    key: str
    """the method"""
    runs: int
    distance: Stat
    cost: Stat


@dataclass(frozen=True)
class ParetoPanel:
    env: str
    objective: str
    """the cost objective (harness.choices.OBJECTIVES)"""
    xlabel: str
    ylabel: str
    fronts: tuple[Front, ...]
    markers: tuple[Marker, ...]
    """the confirmation methods of `<env>-confirm-<profile>`, if any"""


@dataclass(frozen=True)
class ParetoFigure:
    title: str
    panels: tuple[ParetoPanel, ...]
    source: Source


def non_dominated(points: tuple[Point, ...]) -> tuple[Point, ...]:
    """The points no other point dominates (no worse in both objectives, better in one), by cost."""
    def dominates(q: Point, p: Point) -> bool:
        return q.cost <= p.cost and q.distance <= p.distance and (q.cost, q.distance) != (p.cost, p.distance)

    return tuple(sorted((p for p in points if not any(dominates(q, p) for q in points)),
                        key=lambda p: (p.cost, p.distance)))


def cost_axis(objective: str, profile: str) -> str:
    """The cost axis's label; for the counts, how the profile's relate to the paper's units."""
    if objective == "cost":
        return f"{OBJECTIVES[objective]}\n(the {profile} profile's counts / {count_scale(profile):.3g})"
    return f"{OBJECTIVES[objective]} per run"


def gather_pareto(catalog: Catalog, profile: str) -> ParetoFigure:
    """One panel per env and cost objective."""
    studies = catalog.harness_studies(profile, "tpe", False, multi=True)
    if not studies:
        raise MissingData(f"no multi-objective study (`<env>-fixed-mo-cost-{profile}`) in the DBs; run "
                          f"`rig-autotune study --env ENV --profile {profile} --objectives distance,cost`")
    try:
        confirms, notes = confirm_runs(catalog, profile, ())
    except MissingData as error:
        confirms, notes = {}, [f"no confirmation runs drawn as points: {error}"]
    panels, refs = [], []
    for env, env_refs in studies.items():
        for objective in dict.fromkeys(ref.plan.objectives[1] for ref in env_refs):
            fronts = []
            for ref in (r for r in env_refs if r.plan.objectives[1] == objective):
                refs.append(ref)
                points = tuple(Point(r.number, r.values[0], r.values[1], dict(r.params)) for r in ref.complete)
                if points:
                    fronts.append(Front(TPE_METHODS[ref.plan.mode], ref.name, ref.plan.budget, points,
                                        non_dominated(points)))
                else:
                    notes.append(f"`{ref.name}` has no COMPLETE trial yet")
            if not fronts:
                continue
            markers = ()
            if env in confirms:
                confirm_refs, runs = confirms[env]  # with the PBT study's members, a third method's point
                refs.extend(confirm_refs)
                markers = tuple(Marker(m, len(rs), Stat.of([r.value for r in rs]),
                                       Stat.of([r.cost.objective(objective, profile) for r in rs]))
                                for m, rs in by_method(tuple(r for r in runs if r.cost)).items())
            panels.append(ParetoPanel(env, objective, cost_axis(objective, profile),
                                      f"{OBJECTIVES['distance']}, lower is better\n(mean eval image distance, last "
                                      f"{env_refs[0].plan.objective_epochs} epochs;\n{DISTANCE_UNITS})",
                                      tuple(fronts), markers))
    if not panels:
        raise MissingData("; ".join(notes))
    return ParetoFigure("Multi-objective TPE: Pareto fronts of image distance and cost, fixed counts and "
                        "auto-tuning; confirmation runs as mean ± std", tuple(panels),
                        source(profile, list(dict.fromkeys(refs)), notes))


def draw_pareto(data: ParetoFigure) -> Figure:
    """A panel per env: each study's trials faint, its Pareto front as markers joined by a step line (the
    best distance reachable at each cost), the confirmation methods as points with std bars both ways."""
    fig, axes = grid(len(data.panels), min(2, len(data.panels)), panel_size=(6.4, 4.8))
    handles: dict[str, object] = {}
    markers: dict[str, tuple[object, set[int]]] = {}  # a method's errorbar, and its runs in each panel
    for ax, panel in zip(axes, data.panels):
        for front in panel.fronts:
            c = color(front.key)
            ax.scatter([p.cost for p in front.trials], [p.distance for p in front.trials], s=18, color=c, alpha=0.25,
                       lw=0)
            (line,) = ax.step([p.cost for p in front.front], [p.distance for p in front.front], where="post", color=c,
                              lw=1.6, marker="o", ms=5)
            handles.setdefault(f"{label(front.key)}: Pareto front", line)
        for marker in panel.markers:
            bars = ax.errorbar(marker.cost.mean, marker.distance.mean, xerr=marker.cost.std, yerr=marker.distance.std,
                               fmt="D", ms=6, color=color(marker.key), mec="black", mew=0.6, capsize=3, lw=1)
            markers.setdefault(marker.key, (bars, set()))[1].add(marker.runs)
        ax.set_xscale("log")  # fixed counts span 100 to 6000 per epoch, each
        trials = "\n".join(f"{label(f.key)}: {len(f.trials)}/{f.budget} trials, {len(f.front)} on the front"
                           for f in panel.fronts)
        ax.set_title(f"{panel.env}\n{trials}", fontsize=9)
        ax.set_xlabel(panel.xlabel)
        ax.set_ylabel(panel.ylabel)
        ax.grid(alpha=0.3, which="both")
    for key, (bars, runs) in markers.items():
        n = f"{min(runs)}" if len(runs) == 1 else f"{min(runs)}–{max(runs)}"
        handles[f"{label(key)} (confirmation runs, n={n})"] = bars
    handles["every trial (faint)"] = Line2D([], [], color="0.5", alpha=0.4, marker="o", ls="", ms=5)
    finish(fig, data.title, list(handles.values()), list(handles))
    return fig


def _params(params) -> str:
    return ", ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v:,}" for k, v in params.items())


def pareto_markdown(data: ParetoFigure) -> str:
    """Each front's points, and the confirmation methods drawn as points."""
    lines = []
    for panel in data.panels:
        unit = "paper units" if panel.objective == "cost" else "s"
        distance, cost = "final image distance (lower is better)", f"{panel.objective} ({unit}, lower is better)"
        lines += ["", f"{panel.env}, the Pareto fronts (N_e, N_b, N_θ in the paper's units):", "",
                  f"| space | trial | {distance} | {cost} | parameters |",
                  "| --- | ---: | ---: | ---: | --- |"]
        lines += [f"| {label(f.key)} | {p.number} | {p.distance:.3f} | {p.cost:,.0f} | {_params(p.params)} |"
                  for f in panel.fronts for p in f.front]
        if panel.markers:
            lines += ["", f"| confirmation method | runs | {distance} | {cost} |",
                      "| --- | ---: | ---: | ---: |"]
            lines += [f"| {label(m.key)} | {m.runs} | {mean_std(m.distance, 3)} | {mean_std(m.cost)} |"
                      for m in panel.markers]
    return "\n".join(lines)


def section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    return or_missing(TITLE, REPRODUCES, lambda: _write(gather_pareto(catalog, profile), profile, out))


def _write(data: ParetoFigure, profile: str, out: Path) -> list[Section]:
    files = save(draw_pareto(data), out, "pareto")
    runs = [f"{p.env} — " + "; ".join([f"{label(f.key)} ({len(f.trials)}/{f.budget} trials, {len(f.front)} on "
                                       f"the front)" for f in p.fronts] + [f"{label(m.key)} ({m.runs})" for m in p.markers])
            for p in data.panels]
    text = (f"No paper figure: multi-objective TPE (`make study OBJECTIVES=distance,cost`), beyond the paper. Each "
            f"study minimises the final image distance (the single-objective studies' objective) and a cost: the "
            f"run's SAC gradient updates + exploration env steps (warm-up and evaluation excluded) in the paper's "
            f"units, i.e. the profile's counts / {count_scale(profile):.3g} (`OBJECTIVES=distance,cost`), or its "
            f"CPU seconds (`distance,cpu`). A front's step line is the least distance found up to each cost; lower "
            f"left is better. The confirmation runs (their own seeds) are each method's mean ± std.\n\n"
            f"{provenance(data.source, runs)}\n\n{image(files, TITLE)}\n{pareto_markdown(data)}")
    return [Section(TITLE, text, files)]
