"""C1: -β-ELBO rises as classes are added to the data and falls back as they are removed."""

from __future__ import annotations

import numpy as np

from reports.claims.cases import NO_DATA, Cases, Claim, mean_difference, one_sided
from reports.claims.evidence import Evidence
from reports.common import MissingData
from reports.figures.elbo_classes import gather_elbo_classes, stage_ends


def elbo_follows_the_classes(e: Evidence) -> Claim:
    paper = "−β-ELBO rises as classes are added to the data and falls back as they are removed (Fig. 2)."
    rule = ("per (β, z), each run's L at the end of the {0..9} stage minus at the end of the first {0, 1} stage "
            "(rises) and minus at the end of the last (falls back): a one-sided t test of each, > 0")
    units = "−β-ELBO on the stage's held-out images, mean over the runs"
    try:
        studies = gather_elbo_classes(e.catalog, e.profile)
    except MissingData as error:
        return Claim("C1", paper, rule, units, (), NO_DATA, str(error))
    cases, found = Cases(), []
    for data in studies:
        ends = stage_ends(data.classes.mean)
        for band in data.neg_elbo:
            start, top, end = (np.array([v[i] for v in band.values]) for i in ends)
            name = f"{data.study}, {band.key}"
            rise = cases.add(*one_sided(top - start, 1), f"{name}: L does not rise to the ten classes "
                                                         f"({start.mean():,.0f} → {top.mean():,.0f})",
                             f"{name}: the rise {mean_difference(top - start)} is within the noise")
            fall = cases.add(*one_sided(top - end, 1), f"{name}: L does not fall back ({top.mean():,.0f} → "
                                                       f"{end.mean():,.0f})",
                             f"{name}: the fall {mean_difference(top - end)} is within the noise")
            found.append((rise, fall, name, start, top, end, band))
    cases.decide()
    evidence = [f"{name}: {start.mean():,.0f} → {top.mean():,.0f} → {end.mean():,.0f} (std {band.std[ends[1]]:,.0f} "
                f"at the peak, n={band.runs}); {rise.mark} rises, {rise.p}; {fall.mark} falls back, {fall.p}"
                for rise, fall, name, start, top, end, band in found]
    return cases.claim("C1", paper, rule, units, evidence)
