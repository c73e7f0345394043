"""One module per figure or table of REPORT.md: its data class, its pure gather (a Catalog in, the data out, or
MissingData saying what is missing and which command makes it), its draw and its section. FIGURES lists them."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from harness.records import Catalog
from reports.figures import (comparison, counts, coverage, curriculum, elbo_classes, elbo_regime, elbo_robot,
                             goal_strips, optuna_plots, pareto, regime, schedules, selected, sensitivity, totals)
from reports.markdown import Section

FIGURES: tuple[Callable[[Catalog, str, Path], list[Section]], ...] = (
    regime.section, elbo_regime.section, sensitivity.section, elbo_classes.section, elbo_robot.section,
    comparison.section, counts.section, totals.section, selected.section, coverage.section, curriculum.section,
    optuna_plots.section, pareto.section, schedules.section, goal_strips.section,
)
"""the sections after the claims, in REPORT.md's order: the regime and the objective's sensitivity (E5), which the
claims' verdicts depend on, then the paper's order (E1, E2, E3, E4), then Optuna's plots and what goes beyond the
paper"""
