"""What pruning saves: the TPE studies of one env in DBs whose studies differ by their pruner, side by side.

For each DB, each TPE study of ENV at PROFILE (over fixed counts and over xi): its pruner, trials COMPLETE and
PRUNED against the budget, the best objective, the CPU seconds its trials recorded (`cost.cpu_s`, a pruned
trial's up to where it stopped; attempts that were interrupted record none, so their epochs are counted apart),
its wall time, and the DB's confirmation of its best value (`rig-autotune confirm`), mean +- std over the fresh
seeds. Printed as a Markdown table.

    python -m experiments.pruning_cost --db results/quick-v2/nowall.db results/pruning/nowall.db

A study's wall time is the time any of its trials ran (so not the hours it was stopped between reruns); the
row "together" gives the DB's studies' CPU seconds summed and the time any of their trials ran.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

import optuna
from optuna.trial import TrialState

from harness.args import OneLineParser, fail
from harness.definition import OPTUNA_BEST
from harness.helptext import add_profile
from harness.records import Catalog, Stat, open_catalog


@dataclass(frozen=True)
class StudyCost:
    """One TPE study: what it found and what it cost."""

    db: str
    study: str
    mode: str
    pruner: str
    complete: int
    pruned: int
    budget: int
    best: float | None
    """the least objective of its COMPLETE trials (None: none yet)"""
    cpu_s: float
    """the CPU seconds its trials recorded (a pruned one's up to where it stopped)"""
    uncounted_epochs: int
    """epochs whose CPU is not in cpu_s: an attempt that was interrupted (stopped or killed) records no cost, and
    the epochs it saved open its retry's series, which counts only its own"""
    spans: tuple[tuple[datetime, datetime], ...]
    """each ended trial's start and end"""
    confirmed: Stat | None
    """its mode's best value at the DB's confirmation seeds (None: no confirmation runs of it yet)"""


def gather_pruning_cost(catalogs: tuple[Catalog, ...], env: str, profile: str) -> tuple[StudyCost, ...]:
    """Every TPE study of `env` at `profile`, a catalog per DB (their studies share names), with its DB's
    confirmation of its best value."""
    rows = []
    for one in catalogs:
        confirm = one.harness_studies(profile, "confirm", False).get(env, [])[:1]
        by_method: dict[str, list[float]] = {}
        for run in (r for ref in confirm for r in ref.complete if r.cost):
            by_method.setdefault(run.method, []).append(run.value)
        for ref in one.harness_studies(profile, "tpe", False).get(env, []):
            done = ref.complete
            mode = ref.plan.mode
            values = by_method.get(OPTUNA_BEST[mode])
            rows.append(StudyCost(
                ref.db, ref.name, mode, ref.plan.pruner, len(done), ref.pruned, ref.plan.budget,
                min(r.value for r in done) if done else None,
                sum(r.cost.cpu_s for r in ref.runs if r.cost),
                sum(r.attrs.get("resumed_from_epoch", 0) for r in ref.runs if r.state != TrialState.FAIL),
                tuple((r.started, r.ended) for r in ref.runs if r.started and r.ended),
                Stat.of(values) if values else None))
    return tuple(rows)


def _cpu(seconds: float, uncounted: int) -> str:
    return f"{seconds:,.0f}" + (f" (+ {uncounted} epochs of interrupted attempts)" if uncounted else "")


def _wall(spans) -> str:
    """The time some trial ran: the union of the spans, so that the hours a study was stopped between reruns
    do not count."""
    seconds, reach = 0.0, None
    for start, end in sorted(spans):
        if reach is None or start > reach:
            seconds, reach = seconds + (end - start).total_seconds(), end
        elif end > reach:
            seconds, reach = seconds + (end - reach).total_seconds(), end
    hours, rest = divmod(round(seconds), 3600)
    return f"{hours}:{rest // 60:02d}" if spans else "–"


def pruning_markdown(rows: tuple[StudyCost, ...]) -> str:
    """A row per study, then per DB one for its studies together (CPU-s summed, wall the time any of them ran)."""
    lines = ["| DB | study | pruner | trials: complete + pruned / budget | best objective | CPU-s | wall (h:mm) | "
             "confirmed at fresh seeds |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for db in dict.fromkeys(r.db for r in rows):
        mine = [r for r in rows if r.db == db]
        for r in mine:
            best = "–" if r.best is None else f"{r.best:.3f}"
            confirmed = "–" if r.confirmed is None else \
                f"{r.confirmed.mean:.2f} ± {r.confirmed.std:.2f} (n={len(r.confirmed.values)})"
            lines.append(f"| `{db}` | `{r.study}` | {r.pruner} | {r.complete} + {r.pruned} / {r.budget} | {best} | "
                         f"{_cpu(r.cpu_s, r.uncounted_epochs)} | {_wall(r.spans)} | {confirmed} |")
        lines.append(f"| `{db}` | together | | {sum(r.complete for r in mine)} + {sum(r.pruned for r in mine)} / "
                     f"{sum(r.budget for r in mine)} | | "
                     f"{_cpu(sum(r.cpu_s for r in mine), sum(r.uncounted_epochs for r in mine))} | "
                     f"{_wall([span for r in mine for span in r.spans])} | |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = OneLineParser(prog="python -m experiments.pruning_cost", description=__doc__.splitlines()[0])
    parser.add_argument("--db", nargs="+", required=True, help="SQLite files, e.g. an unpruned and a pruned study's")
    parser.add_argument("--env", default="nowall", help="the env whose TPE studies are compared (default: nowall)")
    add_profile(parser, "the profile of the studies compared")
    args = parser.parse_args(argv)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    catalogs = tuple(open_catalog([db]) for db in args.db)
    for catalog in catalogs:
        if catalog.problems:
            fail(catalog.problems[0].replace("`", ""), prog=parser.prog)
    rows = gather_pruning_cost(catalogs, args.env, args.profile)
    if not rows:
        fail(f"no TPE study of {args.env} at profile {args.profile} in {', '.join(args.db)}", prog=parser.prog)
    print(pruning_markdown(rows))


if __name__ == "__main__":
    main()
