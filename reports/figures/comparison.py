"""Paper Fig. 4 (`fig:ablation`): the eval image distance of every confirmation method, one panel per env."""

from __future__ import annotations

from pathlib import Path

from harness.definition import LIMITED_BASELINES, count_scale
from harness.records import Catalog
from reports.common import DISTANCE_LABEL, BandFigure, Panel, band, by_method, confirm_runs, found_refs, source
from reports.markdown import Section, band_section, or_missing

TITLE, REPRODUCES = "Comparison of the methods (E2)", "paper Fig. 4 (`fig:ablation`)"


def gather_comparison(catalog: Catalog, profile: str) -> BandFigure:
    """Eval image distance per method over the epochs, one panel per env (confirmation runs)."""
    found, notes = confirm_runs(catalog, profile, ("image_distance",))
    panels = tuple(Panel(env, DISTANCE_LABEL, tuple(band(m, rs, "image_distance") for m, rs in by_method(runs).items()))
                   for env, (_, runs) in found.items())
    return BandFigure("Evaluation image distance: Optuna with and without auto-tuning, and limited baselines",
                      panels, ncols=min(4, len(panels)), source=source(profile, found_refs(found), notes))


def section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    return or_missing(TITLE, REPRODUCES, lambda: _write(gather_comparison(catalog, profile), profile, out))


def _write(data: BandFigure, profile: str, out: Path) -> list[Section]:
    baselines = "; ".join(f"{b.name}: N_e={b.counts.n_e:,}, N_b={b.counts.n_b:,}, N_θ={b.counts.n_theta:,}"
                          for b in LIMITED_BASELINES)
    extra = (f" Eval image distance after every epoch (lower is better). The limited baselines, in the paper's "
             f"units ({baselines}), run at × {count_scale(profile):.3g} at this profile.")
    return [band_section(TITLE, REPRODUCES, data, out, "comparison", extra)]
