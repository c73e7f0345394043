"""The auto-tuner's regime (beyond the paper): L over the run at the report's profile against the paper
profile's at the same fraction of the run (experiments.elbo_regime), and those runs' clipped epochs and costs."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from harness.records import Catalog, env_order
from reports.common import MissingData, Source, source
from reports.figures.regime import RegimeRun, regime_runs
from reports.markdown import Section, loss, provenance, share, table_section


@dataclass(frozen=True)
class RegimeStage:
    """One point of the paper profile's run, and the profile's L at the same fraction of its own run."""

    name: str
    fraction: float
    paper: float | None
    """None without a paper-profile run (its one stage is then after pretraining)"""
    own: float | None
    """None without a run at the profile, or past the epochs it has stored"""


@dataclass(frozen=True)
class RegimeEnv:
    env: str
    paper: RegimeRun | None
    own: RegimeRun | None
    """the report profile's run"""
    stages: tuple[RegimeStage, ...]
    """after pretraining and after each stored paper epoch"""


@dataclass(frozen=True)
class RegimeComparison:
    profile: str
    envs: tuple[RegimeEnv, ...]
    source: Source


def gather_elbo_regime(catalog: Catalog, profile: str) -> RegimeComparison:
    paper, own = regime_runs(catalog, "paper"), regime_runs(catalog, profile)
    if not paper and not own:
        raise MissingData(f"no elbo-regime study (`elbo-regime-paper`, `elbo-regime-{profile}`) in the DBs; run "
                          f"`python -m experiments.elbo_regime --profile paper` and `--profile {profile}`")
    envs = []
    for env in env_order(set(paper) | set(own)):
        p, o = paper.get(env), own.get(env)
        points = [("after pretraining", 0.0, p and p.pretrain)] + ([
            (f"paper epoch {e} ({(e + 1) / p.planned_epochs:.0%})", (e + 1) / p.planned_epochs, l)
            for e, l in zip(p.epochs, p.neg_elbo)] if p else [])
        stages = tuple(RegimeStage(name, fraction, value, o and o.l_at(fraction)) for name, fraction, value in points)
        envs.append(RegimeEnv(env, p, o, stages))
    refs = {run.study for runs in (paper, own) for run in runs.values()}
    notes = [f"no run at profile {name} of {', '.join(e.env for e in envs if getattr(e, attr) is None)}"
             for name, attr in (("paper", "paper"), (profile, "own")) if any(getattr(e, attr) is None for e in envs)]
    return RegimeComparison(profile, tuple(envs), source(profile, [r for r in catalog.studies if r.name in refs],
                                                         notes))


def elbo_regime_markdown(data: RegimeComparison) -> str:
    profile = data.profile
    lines = [f"experiments.elbo_regime: one autotune run per env at the paper's ξ, at the paper profile and at "
             f"{profile}. L = −β-ELBO of the VAE on held-out images (reference units). A paper epoch i is the "
             f"fraction (i + 1) / its planned epochs of the run; {profile}'s L there is interpolated linearly "
             f"between its own points (0: after pretraining; (j + 1) / its planned epochs after its epoch j). "
             f"Ratio: {profile} / paper.", "", provenance(data.source, []), "",
             f"| env | stage | L paper | L {profile} | ratio |", "| --- | --- | ---: | ---: | ---: |"]
    lines += [f"| {env.env} | {s.name} | {loss(s.paper)} | {loss(s.own)} | "
              f"{'–' if s.own is None or s.paper is None else f'{s.own / s.paper:.2f}'} |"
              for env in data.envs for s in env.stages]
    lines += ["",
              "| env | profile | ξ | seed | epochs stored / planned | N_e at a clip | CPU-s | peak memory (MB) | CPU |",
              "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for env in data.envs:
        for run in dict.fromkeys(r for r in (env.paper, env.own) if r is not None):
            lines.append(f"| {env.env} | {run.profile} | {run.xi:.3f} | {run.seed} | {len(run.epochs)} / "
                         f"{run.planned_epochs} | {share(run.bounds.floor + run.bounds.cap, run.bounds.epochs)} | "
                         f"{run.cpu_s:,.0f} | {run.peak_rss_mb:,.0f} | {run.cpu} |")
    return "\n".join(lines)


def section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    return table_section(f"The auto-tuner's regime: L at {profile} against the paper profile's (beyond the paper)",
                         "no paper figure: whether this profile's L is the paper profile's",
                         lambda: elbo_regime_markdown(gather_elbo_regime(catalog, profile)))
