"""Paper Fig. 2 (`fig:explain_kl_change`): -β-ELBO, KL and -log p over E1's class curriculum, per (β, z)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from harness.records import Catalog, Run
from reports.common import Band, BandFigure, MissingData, Panel, Source, band, source, with_series
from reports.markdown import Section, band_section, or_missing
from reports.style import label
from rig.conventions import CONVENTIONS

TITLE, REPRODUCES = "ELBO against diversity: class curriculum (E1)", "paper Fig. 2 (`fig:explain_kl_change`)"
_W = f"{CONVENTIONS['reference'].test_weight:g}"
ELBO_UNITS = f"{_W}·SSE + β·KL"
"""L in the reference's units on an axis (rig.vae: SSE over an image's values, KL in nats, test-image means)"""
TERMS = (("neg_elbo", "−β-ELBO", f"L = {ELBO_UNITS}"), ("kl", "KL[q(z|x) ‖ p(z)]", "KL (nats)"),
         ("recon", "−log p(x|z) (SSE)", f"{_W}·SSE"))
"""(series key, panel title, axis label) of the terms drawn"""


@dataclass(frozen=True)
class ClassCurriculum:
    """One E1 dataset study: the number of classes over the epochs, and each term's band per (β, z) setting."""

    study: str
    title: str
    classes: Band
    """the number of classes in the data, per epoch"""
    neg_elbo: tuple[Band, ...]
    """the test −β-ELBO, one band per setting"""
    kl: tuple[Band, ...]
    recon: tuple[Band, ...]
    source: Source


def setting_key(beta: float, latent_dim: int) -> str:
    return f"β={beta:g}, z={latent_dim}"


def stage_ends(classes) -> tuple[int, int, int]:
    """The epochs that end the first stage, the largest stage (all classes) and the run, from the
    number of classes per epoch."""
    classes = list(classes)
    first = classes.index(classes[0] + 1) - 1 if classes[0] + 1 in classes else 0
    return first, len(classes) - 1 - classes[::-1].index(max(classes)), len(classes) - 1


def gather_elbo_classes(catalog: Catalog, profile: str) -> tuple[ClassCurriculum, ...]:
    """One record per dataset study with a COMPLETE run."""
    found = []
    for ref in catalog.elbo_studies(profile, "classes"):
        runs = with_series(ref.complete, ("classes", "neg_elbo", "kl", "recon"))
        if not runs:
            continue
        groups: dict[str, list[Run]] = {}
        for run in sorted(runs, key=lambda r: (-r.params["beta"], -r.params["latent_dim"])):
            groups.setdefault(setting_key(run.params["beta"], run.params["latent_dim"]), []).append(run)
        terms = {q: tuple(band(k, rs, q) for k, rs in groups.items()) for q, _, _ in TERMS}
        attrs = ref.elbo
        found.append(ClassCurriculum(
            ref.name, f"{attrs['description']}: {attrs['train_per_class']} train / {attrs['test_per_class']} test "
                      f"images per class and stage, blanks for absent classes, {attrs['stage_epochs']} epochs per stage",
            band("classes in the data", runs, "classes"), terms["neg_elbo"], terms["kl"], terms["recon"],
            source(profile, [ref])))
    if not found:
        raise MissingData(f"no E1 class-curriculum study with a COMPLETE trial at profile {profile}; "
                          f"run `make elbo-diversity PROFILE={profile}`")
    return tuple(found)


def figure(data: ClassCurriculum) -> BandFigure:
    panels = (Panel("class curriculum", "classes", (data.classes,), legend=False),
              *(Panel(title, axis, getattr(data, q)) for q, title, axis in TERMS))
    return BandFigure(data.title, panels, ncols=2, source=data.source)


def classes_markdown(data: ClassCurriculum) -> str:
    """-beta-ELBO at the end of the first {0, 1} stage, of the {0..9} stage and of the run, per setting."""
    lines = ["| setting | runs | −β-ELBO, {0, 1} (first stage) | −β-ELBO, {0..9} | −β-ELBO, {0, 1} (last stage) |",
             "| --- | ---: | ---: | ---: | ---: |"]
    for b in data.neg_elbo:
        cells = " | ".join(f"{b.mean[i]:.1f} ± {b.std[i]:.1f}" for i in stage_ends(data.classes.mean))
        lines.append(f"| {label(b.key)} | {b.runs} | {cells} |")
    return "At the last epoch of a stage (mean ± std over seeds):\n\n" + "\n".join(lines)


def section(catalog: Catalog, profile: str, out: Path) -> list[Section]:
    extra = (" The classes in the data rise from {0, 1} to {0..9} and fall back; test −β-ELBO, KL and "
             "−log p(x|z) (the summed squared error of rig.vae) on held-out images of the same stage.")

    def write(data: ClassCurriculum) -> Section:
        drawn = band_section(f"{TITLE}: {data.study}", REPRODUCES, figure(data), out, data.study, extra)
        return Section(drawn.title, f"{drawn.text}\n\n{classes_markdown(data)}", drawn.files)

    return or_missing(TITLE, REPRODUCES, lambda: [write(data) for data in gather_elbo_classes(catalog, profile)])
