"""`python -m reports`: every figure and table from the study DBs, into figures/ and REPORT.md.

A figure is a gatherer (reports.gather) and a drawer (reports.draw); a figure whose data is missing
becomes a note in REPORT.md saying what is missing and which command makes it.
"""

from __future__ import annotations

import re
import sys
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import matplotlib.pyplot as plt
import optuna

from harness.definition import LIMITED_BASELINES, count_scale
from harness.records import Catalog, open_catalog
from harness.storage import check_writable, local_dbs, shown_url
from reports.claims import ALPHA, ClaimsChange, ClaimsTable, gather_claims, gather_claims_change
from reports.draw import draw_bands, draw_coverage, draw_history, draw_importances, draw_pareto, draw_schedules
from reports.gather import (AT_BOUND, BandFigure, CoverageFigure, MissingData, ParetoFigure, RegimeComparison,
                            RegimeTable, SelectedTable, Source, TotalsTable, coverage_envs, gather_comparison,
                            gather_counts, gather_coverage, gather_curriculum, gather_elbo_classes, gather_elbo_regime,
                            gather_elbo_robot, gather_pareto, gather_regime, gather_schedules, gather_selected,
                            gather_totals, gather_tpe_studies, stage_ends)
from reports.style import label
from rig.envs import CURRICULA

FORMATS = ("png", "pdf")


@dataclass(frozen=True)
class Section:
    """A part of REPORT.md and the files it links to (relative to the output folder)."""

    title: str
    text: str
    files: tuple[str, ...] = ()


def _save(fig, out: Path, name: str) -> tuple[str, ...]:
    files = []
    for fmt in FORMATS:
        path = Path("figures") / f"{name}.{fmt}"
        # A PDF without its creation date: an unchanged figure is then an unchanged file.
        fig.savefig(out / path, dpi=130 if fmt == "png" else None,
                    metadata={"CreationDate": None} if fmt == "pdf" else None)
        files.append(path.as_posix())
    plt.close(fig)
    return tuple(files)


def _image(files: tuple[str, ...], alt: str) -> str:
    return f"![{alt}]({files[0]})\n\n[PDF]({files[1]})"


def _provenance(source: Source, runs: list[str]) -> str:
    by_db: dict[str, list[str]] = {}
    for db, study in source.studies:
        by_db.setdefault(db, []).append(f"`{study}`")
    lines = ["- Data: " + "; ".join(f"`{db}`: {', '.join(studies)}" for db, studies in by_db.items()),
             f"- Profile: `{source.profile}`"]
    lines += [f"- Runs: {line}" for line in runs]
    lines += [f"- Not drawn: {note}" for note in source.notes]
    return "\n".join(lines)


def _band_runs(data: BandFigure) -> list[str]:
    """One line per distinct set of curves: the runs behind each."""
    lines: dict[str, list[str]] = {}
    for panel in data.panels:
        if panel.bands and panel.legend:
            lines.setdefault("; ".join(f"{label(b.key)} ({b.runs})" for b in panel.bands), []).append(panel.title)
    return [f"{', '.join(titles)} — {curves}" for curves, titles in lines.items()]


def _missing(title: str, reproduces: str, error: MissingData) -> Section:
    return Section(title, f"Reproduces {reproduces}.\n\n**Not drawn:** {error}")


def _band_section(title: str, reproduces: str, data: BandFigure, out: Path, name: str, extra: str = "") -> Section:
    files = _save(draw_bands(data), out, name)
    text = f"Reproduces {reproduces}.{extra}\n\n{_provenance(data.source, _band_runs(data))}\n\n{_image(files, title)}"
    return Section(title, text, files)


def comparison_section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    title, reproduces = "Comparison of the methods (E2)", "paper Fig. 4 (`fig:ablation`)"
    try:
        data = gather_comparison(catalog, profile)
    except MissingData as error:
        return [_missing(title, reproduces, error)]
    scale = count_scale(profile)
    baselines = "; ".join(f"{b.name}: N_e={b.counts.n_e:,}, N_b={b.counts.n_b:,}, N_θ={b.counts.n_theta:,}"
                          for b in LIMITED_BASELINES)
    extra = (f" Eval image distance after every epoch (lower is better). The limited baselines, in the paper's "
             f"units ({baselines}), run at × {scale:.3g} at this profile.")
    return [_band_section(title, reproduces, data, out, "comparison", extra)]


def counts_section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    title = "N_e, N_b and N_θ per epoch, and their totals (E2)"
    reproduces = ("the paper's claim in Sec. V-B that auto-tuning always uses fewer gradient updates, exploration "
                  "steps and stored transitions than Optuna's fixed counts (the paper has no figure of it)")
    sections = []
    try:
        sections.append(_band_section(title, reproduces, gather_counts(catalog, profile), out, "counts"))
    except MissingData as error:
        sections.append(_missing(title, reproduces, error))
    try:
        sections.append(Section("Totals per run (E2)", totals_markdown(gather_totals(catalog, profile))))
    except MissingData as error:
        sections.append(_missing("Totals per run (E2)", reproduces, error))
    return sections


def schedule_section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    title = "PBT's schedules of counts beside auto-tuning's (beyond the paper)"
    reproduces = "no paper figure: population-based training over N_e, N_b, N_θ is this project's third method"
    try:
        data = gather_schedules(catalog, profile)
    except MissingData as error:
        return [_missing(title, reproduces, error)]
    files = _save(draw_schedules(data), out, "schedules")
    text = (f"Reproduces {reproduces}. Each member's line is its final lineage: exploit copies a better member's "
            f"state and history, explore scales its counts by 0.8 or 1.2 or draws them afresh.\n\n"
            f"{_provenance(data.source, [])}\n\n{_image(files, title)}")
    return [Section(title, text, files)]


def _stat(stat, digits: int = 0) -> str:
    return f"{stat.mean:,.{digits}f} ± {stat.std:,.{digits}f}"


def totals_markdown(table: TotalsTable) -> str:
    units = f"{table.source.profile}'s units"
    lines = [f"Mean ± std over each method's confirmation runs of the totals the harness recorded per run, in the "
             f"profile's units ({table.source.profile}: the paper's counts × {count_scale(table.source.profile):.3g}). "
             f"N_b is the buffer's capacity, the paper's 'stored transitions'; peak and mean buffer are its occupancy, "
             f"and 'N_b binding' the share of epochs that ended with fewer transitions in it than the run had "
             f"collected: where it is 0%, N_b changed nothing stored, nor the memory, which follows the buffer's "
             f"contents. "
             f"CPU s compares methods only roughly: a seed's VAE pretraining is paid by the first of its runs to reach "
             f"it (the others load it from the cache), and a run resumed from a checkpoint counts its last attempt only.",
             "",
             _provenance(table.source, [f"{env} — " + "; ".join(f"{label(r.method)} ({r.runs})" for r in table.rows
                                                               if r.env == env)
                                        for env in dict.fromkeys(r.env for r in table.rows)]), "",
             f"| env | method | runs | env steps ({units}) | gradient updates ({units}) | N_b (transitions, mean over "
             f"epochs, {units}) | peak buffer (transitions) | mean buffer (transitions) | N_b binding (epochs) | CPU s | "
             f"objective (image distance ‖x_T − x_g‖₂, lower is better) |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    lines += [f"| {r.env} | {label(r.method)} | {r.runs} | {_stat(r.env_steps)} | {_stat(r.grad_updates)} | "
              f"{_stat(r.capacity)} | {_stat(r.peak_buffer)} | {_stat(r.mean_buffer)} | {r.binding.mean:.0%} | "
              f"{_stat(r.cpu_s, 1)} | "
              f"{_stat(r.objective, 3)} |" for r in table.rows]
    claims = []
    for env in dict.fromkeys(r.env for r in table.rows):
        rows = {r.method: r for r in table.rows if r.env == env}
        auto, fixed = rows.get("optuna-best-xi"), rows.get("optuna-best-fixed")
        if auto and fixed:
            ratios = [f"{getattr(auto, key).mean / getattr(fixed, key).mean:.2f}× the {what}"
                      for key, what in (("env_steps", "env steps"), ("grad_updates", "gradient updates"),
                                        ("capacity", "N_b (buffer capacity)"))
                      if getattr(fixed, key).mean > 0]
            claims.append(f"- {env}: auto-tuning used {', '.join(ratios)} of Optuna's best fixed counts "
                          f"(the paper: fewer of each).")
    if claims:
        lines += ["", "Auto-tuning against Optuna's best fixed counts, ratio of the means:", *claims]
    return "\n".join(lines)


def claims_markdown(table: ClaimsTable) -> str:
    lines = [f"Each claim of the paper against this profile's runs ({table.profile}). Each case is a test that tells "
             f"an effect from the seeds' noise: ✓ the claim holds, ✗ it is refuted, ? neither is shown at p < "
             f"{ALPHA:g} (p Holm-adjusted over the claim's cases; 'SE': standard error over the seeds). A claim "
             f"that does not reproduce is a finding about the method at this scale, reported as measured.", "",
             "| claim | the paper | our numbers | verdict |", "| --- | --- | --- | --- |"]
    for c in table.claims:
        numbers = "<br>".join(c.evidence) or "–"
        verdict = f"**{c.verdict}**" + (" on the data so far" if c.missing and c.evidence else "") + "." + \
            (f" Why: {c.reason}." if c.reason else "") + (f" **{c.bounds}.**" if c.bounds else "") + \
            f" Rule: {c.rule}. Units: {c.units}." + (f" Missing: {c.missing}" if c.missing else "")
        lines.append(f"| {c.id} | {c.paper} | {numbers} | {verdict} |")
    return "\n".join(lines)


def claims_change_markdown(change: ClaimsChange, dbs: list[str]) -> str:
    fields = "; ".join(f"`{name}` {before} → {now}" for name, before, now in change.changed) or \
        "none of its fields (the runs' own seeds, counts and ξ aside)"
    lines = [f"The claims of an earlier reproduction at profile {change.profile} (`--before`: "
             f"{', '.join(f'`{db}`' for db in dbs)}) beside this one's, decided by the rules above. What changed in "
             f"the profile between the two, as their runs recorded it: {fields}. A verdict whose auto-tuned runs sat "
             f"at a bound in more than {AT_BOUND:.0%} of their epochs compared the bounds, not the method.", "",
             "| claim | before | now |", "| --- | --- | --- |"]
    for before, now in change.rows:
        cells = [c.verdict + (" on the data so far" if c.missing and c.evidence else "") +
                 (f". {c.bounds}" if c.bounds else "") for c in (before, now)]
        lines.append(f"| {now.id} | {cells[0]} | {cells[1]} |")
    lines += ["", "| env | auto-tuning's epochs with N_e at a bound: before | now |", "| --- | --- | --- |"]
    lines += [f"| {env} | {_percent(before)} | {_percent(now)} |" for env, before, now in change.shares]
    return "\n".join(lines)


def claims_section(catalog: Catalog, profile: str, out: Path, before: Catalog | None = None) -> list[Section]:
    """The claims; with `before` (an earlier reproduction's DBs) also its claims beside these."""
    now = gather_claims(catalog, profile)
    sections = [Section("The paper's claims", claims_markdown(now))]
    if before is not None:
        change = gather_claims_change(before, catalog, profile, now)
        sections.append(Section("The claims before and after a change of the profile (beyond the paper)",
                                claims_change_markdown(change, list(before.read))))
    return sections


def _l(value: float | None) -> str:
    return "–" if value is None else f"{value:,.0f}"


def _share(count: int, epochs: int) -> str:
    return _percent(count / epochs if epochs else None)


def _percent(share: float | None) -> str:
    return "–" if share is None else f"{share:.0%}"


def regime_markdown(table: RegimeTable) -> str:
    profile = table.source.profile
    lines = [f"Per env and auto-tuned method: the share of the epochs after each run's first (whose counts are the "
             f"configured defaults) in which the rule's N_e sat at n_min or n_max of the run's config; and L after "
             f"pretraining (the VAE's held-out −β-ELBO), over the runs at this profile beside the paper profile's "
             f"(experiments.elbo_regime's run of the env at the paper's ξ; – where not measured). Runs at a bound in "
             f"more than {AT_BOUND:.0%} of their epochs compare the bounds, not the method.", "",
             _provenance(table.source, []), "",
             f"| env | method | study | runs | epochs counted | N_e at n_min | N_e at n_max | at a bound "
             f"| L after pretraining ({profile}) | L after pretraining (paper) |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in table.rows:
        b = r.bounds
        share = _share(b.floor + b.cap, b.epochs) + (" (the bounds, not the method)" if b.share > AT_BOUND else "")
        pretrain = "–" if r.pretrain is None else _stat(r.pretrain)
        lines.append(f"| {r.env} | {label(r.method)} | `{r.study}` | {r.runs} | {b.epochs} | "
                     f"{_share(b.floor, b.epochs)} | {_share(b.cap, b.epochs)} | {share} | {pretrain} | "
                     f"{_l(r.paper_pretrain)} |")
    return "\n".join(lines)


def _table_section(title: str, reproduces: str, table: Callable[[], str]) -> list[Section]:
    """A section that is its text alone (tables, no figure), or the note of what its data lacks."""
    try:
        return [Section(title, table())]
    except MissingData as error:
        return [_missing(title, reproduces, error)]


def regime_section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    return _table_section("The auto-tuner's regime: N_e at its bounds (beyond the paper)",
                          "no paper figure: whether the auto-tuner ran inside its clips",
                          lambda: regime_markdown(gather_regime(catalog, profile)))


def elbo_regime_markdown(data: RegimeComparison) -> str:
    profile = data.profile
    lines = [f"experiments.elbo_regime: one autotune run per env at the paper's ξ, at the paper profile and at "
             f"{profile}. L = −β-ELBO of the VAE on held-out images (reference units). A paper epoch i is the "
             f"fraction (i + 1) / its planned epochs of the run; {profile}'s L there is interpolated linearly "
             f"between its own points (0: after pretraining; (j + 1) / its planned epochs after its epoch j). "
             f"Ratio: {profile} / paper.", "", _provenance(data.source, []), "",
             f"| env | stage | L paper | L {profile} | ratio |", "| --- | --- | ---: | ---: | ---: |"]
    lines += [f"| {env.env} | {s.name} | {_l(s.paper)} | {_l(s.own)} | "
              f"{'–' if s.own is None or s.paper is None else f'{s.own / s.paper:.2f}'} |"
              for env in data.envs for s in env.stages]
    lines += ["",
              "| env | profile | ξ | seed | epochs stored / planned | N_e at a clip | CPU-s | peak memory (MB) | CPU |",
              "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for env in data.envs:
        for run in dict.fromkeys(r for r in (env.paper, env.own) if r is not None):
            lines.append(f"| {env.env} | {run.profile} | {run.xi:.3f} | {run.seed} | {len(run.epochs)} / "
                         f"{run.planned_epochs} | {_share(run.bounds.floor + run.bounds.cap, run.bounds.epochs)} | "
                         f"{run.cpu_s:,.0f} | {run.peak_rss_mb:,.0f} "
                         f"| {run.cpu} |")
    return "\n".join(lines)


def elbo_regime_section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    return _table_section(f"The auto-tuner's regime: L at {profile} against the paper profile's (beyond the paper)",
                          "no paper figure: whether this profile's L is the paper profile's",
                          lambda: elbo_regime_markdown(gather_elbo_regime(catalog, profile)))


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
             _provenance(table.source, []), "",
             "| env | ξ | ξ paper | N_e (paper units) | N_e paper | N_b (paper units) | N_b paper | N_θ (paper units) "
             "| N_θ paper | trials fixed / ξ | best objective fixed / ξ (image distance, lower is better) |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for row in table.rows:
        objective = " / ".join("–" if b is None else f"{b.value:.3f}" for b in (row.fixed, row.autotune))
        lines.append(f"| {row.env} | {value(row.autotune, 'xi', 3)} | {paper(row, 'xi')} "
                     f"| {value(row.fixed, 'N_e', 0)} | {paper(row, 'n_e')} | {value(row.fixed, 'N_b', 0)} "
                     f"| {paper(row, 'n_b')} | {value(row.fixed, 'N_theta', 0)} | {paper(row, 'n_theta')} "
                     f"| {trials(row.fixed)} / {trials(row.autotune)} | {objective} |")
    return "\n".join(lines)


def selected_section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    return _table_section("Optuna-selected values against the paper's (E2)", "the list of Sec. V-B",
                          lambda: selected_markdown(gather_selected(catalog, profile)))


def coverage_sections(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    reproduces = "paper Fig. 5 (`fig:coverage_traj`), which shows push"
    envs = coverage_envs(catalog, profile)
    if "push" not in envs:
        envs = ("push", *envs)  # the paper's env: its absence gets a note
    sections = []
    for env in envs:
        title = f"Coverage: {env} (E3)"
        try:
            data: CoverageFigure = gather_coverage(catalog, profile, env)
        except MissingData as error:
            sections.append(_missing(title, reproduces, error))
            continue
        files = _save(draw_coverage(data), out, f"coverage-{env}")
        runs = ["; ".join(f"{label(c.method)} (seed {c.seed})" for c in data.cells[:len(data.methods)])
                + " (one run per method, its lowest seed)"]
        sections.append(Section(title, f"Reproduces {reproduces}. Epochs {', '.join(map(str, data.epochs))} are the "
                                       f"paper's 20 and 40 of 50, scaled to the run's length.\n\n"
                                       f"{_provenance(data.source, runs)}\n\n{_image(files, title)}", files))
    return sections


def classes_markdown(data: BandFigure) -> str:
    """-beta-ELBO at the end of the first {0, 1} stage, of the {0..9} stage and of the run, per setting."""
    lines = ["| setting | runs | −β-ELBO, {0, 1} (first stage) | −β-ELBO, {0..9} | −β-ELBO, {0, 1} (last stage) |",
             "| --- | ---: | ---: | ---: | ---: |"]
    for band in data.panels[1].bands:
        cells = " | ".join(f"{band.mean[i]:.1f} ± {band.std[i]:.1f}" for i in stage_ends(data.panels[0].bands[0].mean))
        lines.append(f"| {label(band.key)} | {band.runs} | {cells} |")
    return "At the last epoch of a stage (mean ± std over seeds):\n\n" + "\n".join(lines)


def robot_markdown(data: BandFigure) -> str:
    lines = ["| condition | runs | test −β-ELBO after the last epoch |", "| --- | ---: | ---: |"]
    lines += [f"| {label(b.key)} | {b.runs} | {b.mean[-1]:.1f} ± {b.std[-1]:.1f} |" for p in data.panels for b in p.bands]
    return "\n".join(lines)


def elbo_sections(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    sections = []
    title, reproduces = "ELBO against diversity: class curriculum (E1)", "paper Fig. 2 (`fig:explain_kl_change`)"
    extra = (" The classes in the data rise from {0, 1} to {0..9} and fall back; test −β-ELBO, KL and "
             "−log p(x|z) (the summed squared error of rig.vae) on held-out images of the same stage.")
    try:
        for data in gather_elbo_classes(catalog, profile):
            study = data.source.studies[0][1]
            section = _band_section(f"{title}: {study}", reproduces, data, out, study, extra)
            sections.append(Section(section.title, f"{section.text}\n\n{classes_markdown(data)}", section.files))
    except MissingData as error:
        sections.append(_missing(title, reproduces, error))
    title = "ELBO against diversity: reach (E1)"
    reproduces = ("paper Fig. 3 (`fig:explain_elbo_on_RIG`), panels (a) Sim:Angles and (b) Sim:Workspace "
                  "(panel (c) is the real robot)")
    try:
        data = gather_elbo_robot(catalog, profile)
        section = _band_section(title, reproduces, data, out, "elbo-robot",
                                " Test −β-ELBO of the VAE on held-out goal images after each epoch.")
        sections.append(Section(title, f"{section.text}\n\n{robot_markdown(data)}", section.files))
    except MissingData as error:
        sections.append(_missing(title, reproduces, error))
    return sections


def curriculum_sections(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    reproduces = "paper Fig. 6 (`fig:curriculum`), panels (a) navigation, ξ = 0.608, and (b) robot, ξ = 1"
    sections = []
    for curriculum in CURRICULA:
        title = f"Curriculum: {curriculum} (E4)"
        try:
            data = gather_curriculum(catalog, profile, curriculum)
        except MissingData as error:
            sections.append(_missing(title, reproduces, error))
            continue
        sections.append(_band_section(title, reproduces, data, out, f"curriculum-{curriculum}",
                                      " Dashed lines: the epochs at which the env switches (unannounced)."))
    return sections


def optuna_sections(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    title = "Optuna's history and hyperparameter importances"
    try:
        refs = gather_tpe_studies(catalog, profile)
    except MissingData as error:
        return [_missing(title, "no paper figure", error)]
    sections = []
    for ref in refs:
        study = optuna.load_study(study_name=ref.name, storage=ref.storage)
        files = _save(draw_history(study), out, f"optuna-history-{ref.name}")
        pruned = ref.pruned
        note = f"- Pruned: {pruned} trials, stopped early by the study's pruner (not drawn)\n" if pruned else ""
        text = f"- Data: `{ref.db}`: `{ref.name}`\n- Profile: `{profile}`\n{note}\n{_image(files, ref.name + ' history')}"
        params = {name for t in study.get_trials(deepcopy=False) for name in t.params}
        if len(params) > 1:
            more = _save(draw_importances(study), out, f"optuna-importance-{ref.name}")
            files += more
            text += f"\n\n{_image(more, ref.name + ' importances')}"
        else:
            text += f"\n\nNo importance plot: the study searches one parameter ({', '.join(params)}), whose " \
                    f"importance is 1 by construction."
        sections.append(Section(f"{title}: {ref.name}", "No paper figure; Optuna's own plots.\n\n" + text, files))
    return sections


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
            lines += [f"| {label(m.key)} | {m.runs} | {_stat(m.distance, 3)} | {_stat(m.cost)} |" for m in panel.markers]
    return "\n".join(lines)


def pareto_section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    title = "Pareto fronts of image distance and cost (beyond the paper)"
    reproduces = "no paper figure; multi-objective TPE, beyond the paper"
    try:
        data = gather_pareto(catalog, profile)
    except MissingData as error:
        return [_missing(title, reproduces, error)]
    files = _save(draw_pareto(data), out, "pareto")
    runs = [f"{p.env} — " + "; ".join([f"{label(f.key)} ({len(f.trials)}/{f.budget} trials, {len(f.front)} on "
                                       f"the front)" for f in p.fronts] + [f"{label(m.key)} ({m.runs})" for m in p.markers])
            for p in data.panels]
    text = (f"No paper figure: multi-objective TPE (`make study OBJECTIVES=distance,cost`), beyond the paper. Each "
            f"study minimises the final image distance (the single-objective studies' objective) and a cost: the "
            f"run's SAC gradient updates + exploration env steps (warm-up and evaluation excluded) in the paper's "
            f"units, i.e. the profile's counts / {count_scale(profile):.3g} (`OBJECTIVES=distance,cost`), or its "
            f"CPU seconds (`distance,cpu`). A front's step line is the least distance found up to each cost; lower "
            f"left is better. The confirmation runs (their own seeds) are each method's mean ± std.\n\n"
            f"{_provenance(data.source, runs)}\n\n{_image(files, title)}\n{pareto_markdown(data)}")
    return [Section(title, text, files)]


SECTIONS: tuple[Callable[[Catalog, str, Path], list[Section]], ...] = (
    regime_section, elbo_regime_section, elbo_sections, comparison_section, counts_section,
    selected_section, coverage_sections, curriculum_sections, optuna_sections, pareto_section, schedule_section,
)
"""after the claims (claims_section), the regime their verdicts depend on, then the paper's order: E1, E2, E3, E4, then
Optuna's plots and what goes beyond the paper"""


def build(dbs: list[str], profile: str, out: Path, urls: list[str] = (), before: list[str] = ()) -> list[Section]:
    """Writes out/figures/* and out/REPORT.md from SQLite files `dbs` and storage URLs `urls` (and, beside the
    claims, those of an earlier reproduction's DBs `before`); the sections written. ValueError, with nothing
    written, if `out` cannot be written or no DB given can be read."""
    check_writable(out, "--out")
    catalog = open_catalog(dbs, urls)
    if (dbs or urls) and not catalog.read:
        raise ValueError(f"no DB could be read: {catalog.problems[0]}".replace("`", ""))
    if catalog.read and profile not in catalog.profiles:
        held = ", ".join(catalog.profiles) or "none"
        raise ValueError(f"the DBs hold no study at profile {profile}; their profiles: {held} (pass --profile)")
    earlier = open_catalog(list(before)) if before else None
    if earlier is not None and profile not in earlier.profiles:
        why = earlier.problems[0] if not earlier.read else f"they hold no study at profile {profile}"
        raise ValueError(f"--before: {why}".replace("`", ""))
    (out / "figures").mkdir(parents=True, exist_ok=True)
    # A figure not drawn this time must not linger from an earlier run. The earlier REPORT.md links
    # every file that run wrote; anything else in figures/ is the user's.
    report_md = out / "REPORT.md"
    for link in re.findall(rf"\]\((figures/[^)/]+\.(?:{'|'.join(FORMATS)}))\)", report_md.read_text()) \
            if report_md.exists() else []:
        (out / link).unlink(missing_ok=True)
    sections = claims_section(catalog, profile, out, earlier) + [s for make in SECTIONS
                                                                 for s in make(catalog, profile, out)]
    report_md.write_text(_header(catalog, bool(dbs or urls), profile) + "".join(
        f"\n## {s.title}\n\n{s.text}\n" for s in sections))
    return sections


def _header(catalog: Catalog, given: bool, profile: str) -> str:
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = ["# rig-autotune: report", "",
             f"Written by `python -m reports` (`make report`) on {stamp}, at profile **{profile}**, from the "
             f"study DBs below and nothing else. Curves and tables are the mean ± one standard deviation over runs "
             f"(ddof 1); "
             f"epochs count from 0; N_e, N_b, N_θ in figures are the profile's (× {count_scale(profile):.3g} of the "
             f"paper's), in tables of Optuna's choices the paper's.", ""]
    if not given:
        lines.append("**No study DB was given or found** (*.db here): every figure below is a note.")
    for db in catalog.read:
        names = [s.name for s in catalog.studies if s.db == db]
        lines.append(f"- `{db}`: {', '.join(f'`{n}`' for n in names) or 'no studies'}")
    lines += [f"- **Problem:** {p}" for p in catalog.problems]
    others = [p for p in catalog.profiles if p != profile]
    if others:
        lines += ["", f"The DBs also hold studies at profile(s) {', '.join(others)}: "
                      f"`make report PROFILE={others[0]}` reports those."]
    return "\n".join(lines) + "\n"


def main(args) -> None:
    """The report that `python -m reports` asks for, its arguments parsed (reports.__main__); ValueError
    with one line when it cannot be written."""
    urls = args.storage or []
    dbs = list(args.db or []) if args.db is not None or urls else list(map(str, local_dbs()))
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    start = time.perf_counter()
    sections = build(dbs, args.profile, args.out, urls, args.before)
    drawn = sum(len(s.files) for s in sections)
    notes = sum("**Not drawn:**" in s.text for s in sections)
    read = ", ".join([*dbs, *map(shown_url, urls)]) or "no DB"
    print(f"wrote {args.out / 'REPORT.md'} and {drawn} figure files ({notes} sections are notes) from {read} "
          f"in {time.perf_counter() - start:.1f} s", file=sys.stderr)
