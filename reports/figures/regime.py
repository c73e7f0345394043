"""The auto-tuner's regime (beyond the paper): how often each auto-tuned method's N_e sat at the rule's clips, and
L after pretraining beside the paper profile's."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from harness.definition import TPE_METHODS
from harness.records import Catalog, Run, Stat, StudyRef, env_order
from reports.common import MissingData, Source, by_method, source, with_series
from reports.markdown import Section, loss, mean_std, provenance, share, table_section
from reports.style import label

TITLE = "The auto-tuner's regime: N_e at its bounds (beyond the paper)"
REPRODUCES = "no paper figure: whether the auto-tuner ran inside its clips"
AT_BOUND = 0.5
"""auto-tuned runs with N_e at a bound in more than this share of their epochs: a comparison with them
compares the bounds (n_min, n_max), not the method"""


@dataclass(frozen=True)
class Bounds:
    """How often a run's N_e sat at the rule's clips, its first epoch left out (its counts are the
    configured defaults, not the rule's)."""

    floor: int
    """epochs with N_e at n_min"""
    cap: int
    """epochs with N_e at n_max"""
    epochs: int
    """the epochs counted"""

    @classmethod
    def of(cls, n_e: Sequence[int], config: Mapping) -> Bounds:
        tuned = list(n_e)[1:]
        return cls(sum(n == config["n_min"] for n in tuned), sum(n == config["n_max"] for n in tuned), len(tuned))

    def __add__(self, other: Bounds) -> Bounds:
        return Bounds(self.floor + other.floor, self.cap + other.cap, self.epochs + other.epochs)

    @property
    def share(self) -> float:
        """the share of the epochs counted at either bound"""
        return (self.floor + self.cap) / self.epochs if self.epochs else float("nan")


@dataclass(frozen=True)
class RegimeRun:
    """experiments.elbo_regime's autotune run of one env at one profile, at the paper's ξ."""

    env: str
    profile: str
    study: str
    xi: float
    seed: int
    planned_epochs: int
    """the profile's epochs: epoch j ends the fraction (j + 1) / planned_epochs of the run"""
    pretrain: float
    """L after pretraining"""
    epochs: tuple[int, ...]
    neg_elbo: tuple[float, ...]
    """L after each epoch stored"""
    bounds: Bounds
    cpu_s: float
    peak_rss_mb: float
    cpu: str
    """the CPU's name"""

    def l_at(self, fraction: float) -> float | None:
        """L at `fraction` of the run, linear between its points (0: after pretraining, (j + 1) / planned_epochs:
        after epoch j); None past the epochs stored."""
        xs = [0.0, *((e + 1) / self.planned_epochs for e in self.epochs)]
        return float(np.interp(fraction, xs, [self.pretrain, *self.neg_elbo])) if fraction <= xs[-1] + 1e-9 else None


def regime_runs(catalog: Catalog, profile: str) -> dict[str, RegimeRun]:
    """The elbo-regime runs at `profile` by env, each env's longest (most epochs stored)."""
    found: dict[str, RegimeRun] = {}
    for ref in catalog.select(lambda s: s.regime is not None and s.regime.get("profile") == profile):
        for run in ref.complete:
            env, series = run.attrs["env"], run.series
            if found.get(env) and len(found[env].epochs) >= len(series["epoch"]):
                continue
            found[env] = RegimeRun(env, profile, ref.name, run.attrs["xi"], run.seed, run.attrs["planned_epochs"],
                                   run.pretrain_neg_elbo, series["epoch"], series["neg_elbo"],
                                   Bounds.of(series["n_e"], run.config), run.cost.cpu_s, run.cost.peak_rss_mb,
                                   run.attrs.get("cpu", "unknown"))
    return {env: found[env] for env in env_order(found)}


@dataclass(frozen=True)
class RegimeRow:
    """One auto-tuned method's runs of one env or curriculum: how often the rule's N_e sat at a bound."""

    env: str
    method: str
    study: str
    runs: int
    bounds: Bounds
    """summed over the runs"""
    pretrain: Stat | None
    """L after pretraining (the trials' `pretrain` attribute), None where the runs lack it"""
    paper_pretrain: float | None
    """L after pretraining of the paper profile's elbo-regime run of the env, None without one"""


@dataclass(frozen=True)
class RegimeTable:
    rows: tuple[RegimeRow, ...]
    source: Source


def gather_regime(catalog: Catalog, profile: str) -> RegimeTable:
    """Per env and auto-tuned method (the confirmation's best or given ξ, the TPE studies over ξ, the
    curricula's ξ runs)."""
    paper = regime_runs(catalog, "paper")
    groups: list[tuple[str, str, StudyRef, tuple[Run, ...]]] = []
    for curricula in (False, True):
        for env, refs in catalog.harness_studies(profile, "confirm", curricula).items():
            tuned = tuple(r for r in refs[0].complete if r.mode == "autotune")
            groups += [(env, method, refs[0], tuple(runs)) for method, runs in by_method(tuned).items()]
    for multi in (False, True):
        for env, refs in catalog.harness_studies(profile, "tpe", False, multi).items():
            groups += [(env, TPE_METHODS["autotune"], ref, ref.complete) for ref in refs if ref.plan.mode == "autotune"]
    order = {env: i for i, env in enumerate(dict.fromkeys(env for env, *_ in groups))}
    rows, refs = [], []
    for env, method, ref, runs in sorted(groups, key=lambda g: order[g[0]]):  # stable: confirmation first
        runs = tuple(r for r in with_series(runs, ("n_e",)) if r.config is not None)
        if not runs:
            continue
        refs.append(ref)
        pretrained = [r.pretrain_neg_elbo for r in runs if r.pretrain_neg_elbo is not None]
        rows.append(RegimeRow(env, method, ref.name, len(runs),
                              sum((Bounds.of(r.series["n_e"], r.config) for r in runs), Bounds(0, 0, 0)),
                              Stat.of(pretrained) if pretrained else None,
                              paper[env].pretrain if env in paper else None))
    if not rows:
        raise MissingData(f"no auto-tuned run at profile {profile} (a confirmation study's, or a TPE study's over "
                          f"ξ); run `rig-autotune study --env ENV --profile {profile}`")
    return RegimeTable(tuple(rows), source(profile, list(dict.fromkeys(refs))))


def regime_markdown(table: RegimeTable) -> str:
    profile = table.source.profile
    lines = [f"Per env and auto-tuned method: the share of the epochs after each run's first (whose counts are the "
             f"configured defaults) in which the rule's N_e sat at n_min or n_max of the run's config; and L after "
             f"pretraining (the VAE's held-out −β-ELBO), over the runs at this profile beside the paper profile's "
             f"(experiments.elbo_regime's run of the env at the paper's ξ; – where not measured). Runs at a bound in "
             f"more than {AT_BOUND:.0%} of their epochs compare the bounds, not the method.", "",
             provenance(table.source, []), "",
             f"| env | method | study | runs | epochs counted | N_e at n_min | N_e at n_max | at a bound "
             f"| L after pretraining ({profile}) | L after pretraining (paper) |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in table.rows:
        b = r.bounds
        at = share(b.floor + b.cap, b.epochs) + (" (the bounds, not the method)" if b.share > AT_BOUND else "")
        pretrain = "–" if r.pretrain is None else mean_std(r.pretrain)
        lines.append(f"| {r.env} | {label(r.method)} | `{r.study}` | {r.runs} | {b.epochs} | "
                     f"{share(b.floor, b.epochs)} | {share(b.cap, b.epochs)} | {at} | {pretrain} | "
                     f"{loss(r.paper_pretrain)} |")
    return "\n".join(lines)


def section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    return table_section(TITLE, REPRODUCES, lambda: regime_markdown(gather_regime(catalog, profile)))
