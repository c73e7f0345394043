"""Sec. V-B's list: the best trial of each env's two TPE studies, next to the values the paper's Optuna selected."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.common_xi import XiCurve
from harness.definition import PaperResult
from harness.records import Catalog, StudyRef
from reports.common import MissingData, Source, source
from reports.markdown import Section, provenance, table_section
from studies import load

TITLE, REPRODUCES = "Optuna-selected values against the paper's (E2)", "the list of Sec. V-B"
EDGE = 0.05
"""a best ξ in the outer 5% of its study's range (log scale) sits at its edge, where the best may lie beyond it"""


@dataclass(frozen=True)
class Best:
    study: str
    complete: int
    pruned: int
    """trials stopped by the study's pruner: counted in its budget, in no curve"""
    budget: int
    params: dict
    value: float


@dataclass(frozen=True)
class SelectedRow:
    env: str
    fixed: Best | None
    autotune: Best | None
    paper: PaperResult | None


@dataclass(frozen=True)
class XiEdge:
    """An env's best ξ at an end of the range its TPE study searched."""

    env: str
    xi_range: tuple[float, float]
    best: float
    """the best trial's ξ"""
    smoothed: float | None
    """where the smoothed curve of the study's trials (claim C7's, harness.common_xi) is lowest; None where too few
    trials to fit one"""
    bound: float
    """the end it sits at: where the best trial is in the outer EDGE of the range, else where the curve is lowest"""


@dataclass(frozen=True)
class SelectedTable:
    rows: tuple[SelectedRow, ...]
    source: Source
    edges: tuple[XiEdge, ...] = ()
    """the envs whose best ξ sits at an end of its range"""


def _paper(env: str) -> PaperResult | None:
    """The paper's published values, from the env's study definition."""
    try:
        return load(env).paper
    except ValueError:  # an env without a definition in studies/: no paper values
        return None


def gather_selected(catalog: Catalog, profile: str) -> SelectedTable:
    studies = catalog.harness_studies(profile, "tpe", False)
    if not studies:
        raise MissingData(f"no TPE study (`<env>-fixed-{profile}`, `<env>-autotune-{profile}`) in the DBs; "
                          f"run `rig-autotune study --env ENV --profile {profile}`")
    rows, refs, edges = [], [], []
    for env, env_refs in studies.items():
        best = {}
        for ref in env_refs:
            refs.append(ref)
            if ref.complete:
                top = min(ref.complete, key=lambda r: r.value)
                best[ref.plan.mode] = Best(ref.name, len(ref.complete), ref.pruned, ref.plan.budget,
                                           dict(top.params), top.value)
                if ref.plan.mode == "autotune" and (edge := _xi_edge(env, ref, top.params["xi"])):
                    edges.append(edge)
        rows.append(SelectedRow(env, best.get("fixed"), best.get("autotune"), _paper(env)))
    return SelectedTable(tuple(rows), source(profile, refs), tuple(edges))


def _xi_edge(env: str, ref: StudyRef, best: float) -> XiEdge | None:
    """The edge the best ξ of a study over ξ sits at, None where it sits inside its range."""
    low, high = ref.plan.xi
    position = np.log(best / low) / np.log(high / low) if high > low else 0.5
    try:
        smoothed = XiCurve(env, tuple(r.params["xi"] for r in ref.complete), tuple(r.value for r in ref.complete),
                           ref.plan.xi).lowest[0]
    except ValueError:  # too few trials to fit a curve, or one that falls below 0
        smoothed = None
    ends = [bound for bound, near in ((low, position <= EDGE), (high, position >= 1 - EDGE)) if near] + \
        [bound for bound in (low, high) if smoothed is not None and np.isclose(smoothed, bound)]
    return XiEdge(env, ref.plan.xi, best, smoothed, ends[0]) if ends else None


def selected_markdown(table: SelectedTable) -> str:
    def value(best, key, digits):
        if best is None or key not in best.params:
            return "–"
        return f"{best.params[key]:.{digits}f}" if digits else f"{best.params[key]:,}"

    def paper(row, key):
        if row.paper is None:
            return "–"
        return f"{row.paper.xi:.3f}" if key == "xi" else f"{getattr(row.paper.counts, key):,}"

    def trials(best):
        pruned = f" + {best.pruned} pruned" if best and best.pruned else ""
        return "–" if best is None else f"{best.complete}{pruned}/{best.budget}"

    lines = ["Each env's best COMPLETE trial of its two TPE studies (N_e, N_b, N_θ in the paper's units), next to "
             "the values the paper's Optuna selected (Sec. V-B).", "",
             provenance(table.source, []), "",
             "| env | ξ | ξ paper | N_e (paper units) | N_e paper | N_b (paper units) | N_b paper | N_θ (paper units) "
             "| N_θ paper | trials fixed / ξ | best objective fixed / ξ (image distance, lower is better) |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for row in table.rows:
        objective = " / ".join("–" if b is None else f"{b.value:.3f}" for b in (row.fixed, row.autotune))
        lines.append(f"| {row.env} | {value(row.autotune, 'xi', 3)} | {paper(row, 'xi')} "
                     f"| {value(row.fixed, 'N_e', 0)} | {paper(row, 'n_e')} | {value(row.fixed, 'N_b', 0)} "
                     f"| {paper(row, 'n_b')} | {value(row.fixed, 'N_theta', 0)} | {paper(row, 'n_theta')} "
                     f"| {trials(row.fixed)} / {trials(row.autotune)} | {objective} |")
    if table.edges:
        lines += ["", f"Where a best ξ sits at an edge of the range its study searched (its best trial in the "
                      f"outer {EDGE:.0%} of it on a log scale, or the trials' smoothed curve, C7's quadratic in log "
                      f"ξ, lowest at an end), the best may lie beyond the range; a study definition can widen it "
                      f"(docs/studies.md, the TPE studies):"]
        lines += [f"- {e.env}: best ξ {e.best:.3f} in [{e.xi_range[0]:g}, {e.xi_range[1]:g}], at its "
                  f"{'top' if e.bound == e.xi_range[1] else 'bottom'}" +
                  (f"; the smoothed curve is lowest at ξ {e.smoothed:.3g}" if e.smoothed is not None else "") + "."
                  for e in table.edges]
    return "\n".join(lines)


def section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    return table_section(TITLE, REPRODUCES, lambda: selected_markdown(gather_selected(catalog, profile)))
