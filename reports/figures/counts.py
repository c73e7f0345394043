"""N_e, N_b and N_θ each method used over the epochs (the paper has no figure of it)."""

from __future__ import annotations

from pathlib import Path

from harness.definition import count_scale
from harness.records import Catalog
from reports.common import (COUNT_SERIES, BandFigure, Panel, band, by_method, confirm_runs, count_label, found_refs,
                            source)
from reports.markdown import Section, band_section, or_missing

TITLE = "N_e, N_b and N_θ per epoch, and their totals (E2)"
REPRODUCES = ("the paper's claim in Sec. V-B that auto-tuning always uses fewer gradient updates, exploration "
              "steps and stored transitions than Optuna's fixed counts (the paper has no figure of it)")


def gather_counts(catalog: Catalog, profile: str) -> BandFigure:
    """One row of three panels per env."""
    found, notes = confirm_runs(catalog, profile, tuple(k for k, _, _ in COUNT_SERIES))
    panels = tuple(Panel(f"{env}: {name}", count_label(ylabel, profile),
                         tuple(band(m, rs, key) for m, rs in by_method(runs).items()), log=True)
                   for env, (_, runs) in found.items() for key, name, ylabel in COUNT_SERIES)
    return BandFigure(f"N_e, N_b and N_θ per epoch at profile {profile} (the paper's counts × "
                      f"{count_scale(profile):.3g})", panels, ncols=3, source=source(profile, found_refs(found), notes))


def section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    return or_missing(TITLE, REPRODUCES,
                      lambda: [band_section(TITLE, REPRODUCES, gather_counts(catalog, profile), out, "counts")])
