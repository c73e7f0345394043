"""E5, the sensitivity experiment (beyond the paper): per env, each limited baseline's paired effect on the final
image distance against the paper's counts at the same seeds. It shows what the objective can detect at a profile:
where a crippled baseline scores as the paper's counts do, no comparison of counts on that env says more (C3 reads
each env's smallest effect)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Mapping

import numpy as np
from scipy import stats

from harness.definition import DEFAULT_COUNTS, DEFAULT_FIXED, LIMITED_BASELINES, PAPER_COUNTS, count_scale
from harness.records import Catalog, Stat
from reports.common import ALPHA, MissingData, Source, by_method, holm, paired, source
from reports.markdown import Section, mean_std, p_text, provenance, table_section
from reports.style import label

TITLE = "Sensitivity of the objective to the counts (E5, beyond the paper)"
REPRODUCES = ("no paper figure: whether the final image distance tells the paper's counts from each limited baseline "
              "(the paper: each does worse, Fig. 4)")
REFERENCES = (PAPER_COUNTS, DEFAULT_COUNTS)
"""the method each env's baselines are compared with: the paper's selected counts, else its default counts"""


@dataclass(frozen=True)
class Effect:
    """A limited baseline against the reference counts, on the seeds both ran."""

    baseline: str
    """its method name (harness.definition.LIMITED_BASELINES)"""
    objective: Stat
    """its final image distance (the trial value) over its runs"""
    seeds: int
    """the seeds paired"""
    mean: float
    """the mean paired difference, the baseline's distance minus the reference's: > 0, the baseline does worse"""
    low: float
    """the lower bound of the difference's 95% confidence interval (t, paired)"""
    high: float
    """its upper bound"""
    p: float
    """a two-sided paired t test of a difference of 0"""
    p_holm: float = 1.0
    """p, Holm-adjusted over the env's limited baselines"""

    @property
    def detected(self) -> bool:
        return self.p_holm < ALPHA


@dataclass(frozen=True)
class SensitivityRow:
    env: str
    study: str
    reference: str
    """PAPER_COUNTS, or DEFAULT_COUNTS for an env the paper selected none for"""
    counts: Mapping
    """the reference's N_e, N_b, N_theta in the paper's units"""
    objective: Stat
    """the reference's final image distance over its runs"""
    effects: tuple[Effect, ...]
    """one per limited baseline with runs on at least two of the reference's seeds"""

    @property
    def effect_sizes(self) -> dict[str, float]:
        """Each baseline's mean effect, by name: what an equivalence margin must stay below (C3)."""
        return {e.baseline: e.mean for e in self.effects}


@dataclass(frozen=True)
class SensitivityTable:
    rows: tuple[SensitivityRow, ...]
    source: Source


def gather_sensitivity(catalog: Catalog, profile: str) -> SensitivityTable:
    """Per env with a sensitivity study at `profile` (the static envs, then the curricula)."""
    studies = {env: refs[0] for curricula in (False, True)
               for env, refs in catalog.harness_studies(profile, "sensitivity", curricula).items()}
    if not studies:
        raise MissingData(f"no sensitivity study (`<env>-sensitivity-{profile}`) in the DBs; run "
                          f"`rig-autotune sensitivity --env ENV --profile {profile}`")
    rows, notes = [], []
    for env, ref in studies.items():
        groups = by_method(ref.complete)
        reference = next((m for m in REFERENCES if m in groups), None)
        if reference is None:
            notes.append(f"{env}: `{ref.name}` has no COMPLETE run of the reference counts yet")
            continue
        base = {r.seed: r.value for r in groups[reference]}
        effects = [effect for b in LIMITED_BASELINES
                   if (effect := _effect(b.name, groups.get(b.name, []), base)) is not None]
        adjusted = holm([e.p for e in effects])[1] if effects else []
        rows.append(SensitivityRow(env, ref.name, reference, dict(groups[reference][0].params),
                                   Stat.of(list(base.values())),
                                   tuple(replace(e, p_holm=p) for e, p in zip(effects, adjusted))))
        if len(effects) < len(LIMITED_BASELINES):
            notes.append(f"{env}: {len(LIMITED_BASELINES) - len(effects)} limited baseline(s) without COMPLETE runs "
                         f"on two of the reference's seeds yet")
    if not rows:
        raise MissingData("; ".join(notes))
    return SensitivityTable(tuple(rows), source(profile, studies.values(), notes))


def _effect(name: str, runs: list, base: dict) -> Effect | None:
    ours, theirs = paired({r.seed: r.value for r in runs}, base)
    if len(ours) < 2:
        return None
    test = stats.ttest_rel(ours, theirs)
    interval = test.confidence_interval(1 - ALPHA)
    return Effect(name, Stat.of([r.value for r in runs]), len(ours), float(np.mean(ours - theirs)),
                  float(interval.low), float(interval.high), float(np.nan_to_num(test.pvalue, nan=1.0)))


def sensitivity_markdown(table: SensitivityTable) -> str:
    profile = table.source.profile
    lines = [f"Per env, the final image distance (the objective: mean eval distance over the last epochs) of each "
             f"limited baseline against a reference, on the seeds both ran (`rig-autotune sensitivity`): the paper's "
             f"Optuna-selected fixed counts of the env, or for an env the paper selected none for its default counts "
             f"(N_e {DEFAULT_FIXED.n_e:,}, N_b {DEFAULT_FIXED.n_b:,}, N_θ {DEFAULT_FIXED.n_theta:,}), all in the "
             f"paper's units and run at × {count_scale(profile):.3g} at {profile}. The effect is the mean paired "
             f"difference, the baseline's minus the reference's (> 0: the baseline does worse), with its 95% "
             f"confidence interval; p is a two-sided paired t test, Holm-adjusted over the env's baselines. A baseline "
             f"whose effect is not detected at p < {ALPHA:g} scores as the reference does: there the objective cannot "
             f"tell those counts apart, and an equivalence of two methods within a margin wider than the smallest "
             f"effect would say nothing (C3).", "",
             provenance(table.source, []), "",
             "| env | reference (N_e, N_b, N_θ, paper units) | reference: image distance | limited baseline | "
             "baseline: image distance | effect (baseline − reference) | 95% CI | p (Holm) | seeds | detected |",
             "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | --- |"]
    for row in table.rows:
        counts = ", ".join(f"{row.counts[k]:,}" for k in ("N_e", "N_b", "N_theta"))
        for e in row.effects:
            verdict = ("worse" if e.mean > 0 else "better") if e.detected else "not detected"
            lines.append(f"| {row.env} | {label(row.reference)}: {counts} | {mean_std(row.objective, 3)} | "
                         f"{label(e.baseline)} | {mean_std(e.objective, 3)} | {e.mean:+.3f} | "
                         f"[{e.low:+.3f}, {e.high:+.3f}] | {p_text(e.p_holm)} | {e.seeds} | {verdict} |")
    return "\n".join(lines)


def section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    return table_section(TITLE, REPRODUCES, lambda: sensitivity_markdown(gather_sensitivity(catalog, profile)))
