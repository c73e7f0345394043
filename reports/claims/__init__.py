"""The paper's claims C1-C6, and C7 beyond the paper, each decided against the study DBs by a rule stated with it.

A claim is one function, Evidence -> Claim, in a module of its own, listed in CLAIMS. It reads the named records of
the figures' gatherers (reports.figures) and decides each of its cases by a test that tells an effect from the
seeds' noise (reports.claims.cases); a claim whose data is missing gets the verdict "no data" and the command that
makes the data. Each rule is written once, in its claim, and shown in its row of REPORT.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from harness.records import Catalog
from reports.claims.baselines import limited_baselines_do_worse
from reports.claims.cases import ALPHA, INCONCLUSIVE, NO_DATA, NOT_REPRODUCED, PARTLY, REPRODUCED, Claim
from reports.claims.classes import elbo_follows_the_classes
from reports.claims.common_xi import one_xi_for_every_env
from reports.claims.counts import autotuning_uses_fewer_counts
from reports.claims.curricula import counts_rise_after_each_switch
from reports.claims.evidence import Evidence, gather_evidence
from reports.claims.performance import best_xi_performs_as_well
from reports.claims.robot import elbo_follows_the_view

__all__ = ["ALPHA", "CLAIMS", "INCONCLUSIVE", "NO_DATA", "NOT_REPRODUCED", "PARTLY", "REPRODUCED", "Claim",
           "ClaimsTable", "gather_claims"]

CLAIMS: tuple[Callable[[Evidence], Claim], ...] = (
    elbo_follows_the_classes, elbo_follows_the_view, best_xi_performs_as_well, autotuning_uses_fewer_counts,
    limited_baselines_do_worse, counts_rise_after_each_switch, one_xi_for_every_env,
)
"""C1-C6, then C7 (beyond the paper), in REPORT.md's order"""


@dataclass(frozen=True)
class ClaimsTable:
    profile: str
    claims: tuple[Claim, ...]
    at_bound: tuple[tuple[str, float], ...] = ()
    """per env, the share of its auto-tuned confirmation epochs with N_e at a bound (what `bounds` is decided on)"""


def gather_claims(catalog: Catalog, profile: str) -> ClaimsTable:
    """Every claim with its numbers and verdict, from whatever the DBs hold."""
    evidence = gather_evidence(catalog, profile)
    return ClaimsTable(profile, tuple(claim(evidence) for claim in CLAIMS), tuple(evidence.at_bound.items()))
