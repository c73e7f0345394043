"""The totals per run of every confirmation method: env steps, gradient updates, buffer capacity and occupancy,
whether the capacity bound, CPU, and the objective."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.definition import count_scale
from harness.records import Catalog, Stat
from reports.common import MissingData, Source, by_method, confirm_runs, found_refs, source
from reports.figures.counts import REPRODUCES
from reports.markdown import Section, mean_std, provenance, table_section
from reports.style import label

TITLE = "Totals per run (E2)"


@dataclass(frozen=True)
class TotalsRow:
    env: str
    method: str
    runs: int
    env_steps: Stat
    grad_updates: Stat
    capacity: Stat
    """N_b, the replay buffer's capacity (the paper's 'stored transitions'), mean over epochs"""
    peak_buffer: Stat
    """peak replay-buffer transitions (its occupancy, which follows from the env steps)"""
    mean_buffer: Stat
    """mean replay-buffer transitions over epochs"""
    binding: Stat
    """per run, the share of its epochs that ended with fewer transitions in the buffer than the run had collected
    (warm-up included): N_b had dropped some. Where it is 0, N_b changed nothing the run stored, nor its memory
    (the buffer's storage follows its contents)"""
    cpu_s: Stat
    objective: Stat
    """the trial value: mean eval image distance over the last epochs"""
    seeds: tuple[int | None, ...] = ()
    """each run's seed, in the order of every Stat's values"""


@dataclass(frozen=True)
class TotalsTable:
    rows: tuple[TotalsRow, ...]
    source: Source


def gather_totals(catalog: Catalog, profile: str) -> TotalsTable:
    found, notes = confirm_runs(catalog, profile, ("n_b", "buffer_size", "env_steps"))
    rows = []
    for env, (_, runs) in found.items():
        for method, group in by_method(tuple(r for r in runs if r.cost)).items():
            cost = lambda key: Stat.of([getattr(r.cost, key) for r in group])  # noqa: E731
            binding = [np.mean(np.asarray(r.series["buffer_size"])
                               < r.config["warmup_steps"] + np.asarray(r.series["env_steps"])) for r in group]
            rows.append(TotalsRow(env, method, len(group), cost("env_steps"), cost("grad_updates"),
                                  Stat.of([np.mean(r.series["n_b"]) for r in group]),
                                  cost("peak_buffer_transitions"), cost("mean_buffer_transitions"), Stat.of(binding),
                                  cost("cpu_s"), Stat.of([r.value for r in group]), tuple(r.seed for r in group)))
    if not rows:
        raise MissingData("the confirmation runs carry no cost totals")
    return TotalsTable(tuple(rows), source(profile, found_refs(found), notes))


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
             provenance(table.source, [f"{env} — " + "; ".join(f"{label(r.method)} ({r.runs})" for r in table.rows
                                                              if r.env == env)
                                       for env in dict.fromkeys(r.env for r in table.rows)]), "",
             f"| env | method | runs | env steps ({units}) | gradient updates ({units}) | N_b (transitions, mean over "
             f"epochs, {units}) | peak buffer (transitions) | mean buffer (transitions) | N_b binding (epochs) | CPU s | "
             f"objective (image distance ‖x_T − x_g‖₂, lower is better) |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    lines += [f"| {r.env} | {label(r.method)} | {r.runs} | {mean_std(r.env_steps)} | {mean_std(r.grad_updates)} | "
              f"{mean_std(r.capacity)} | {mean_std(r.peak_buffer)} | {mean_std(r.mean_buffer)} | {r.binding.mean:.0%} | "
              f"{mean_std(r.cpu_s, 1)} | {mean_std(r.objective, 3)} |" for r in table.rows]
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


def section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    return table_section(TITLE, REPRODUCES, lambda: totals_markdown(gather_totals(catalog, profile)))
