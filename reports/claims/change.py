"""The claims of an earlier reproduction at this profile's name (say, before its profile changed) beside this one's,
decided by the same rules, with what changed in the profile between the two."""

from __future__ import annotations

from dataclasses import dataclass

from harness.records import Catalog
from reports.claims import Claim, ClaimsTable, gather_claims

RUN_FIELDS = frozenset({"env", "mode", "seed", "vae_seed", "xi", "n_e", "n_b", "n_theta", "threads", "device"})
"""the config fields a run sets for itself (its env, method, seed and counts, where it ran), not its profile's"""


@dataclass(frozen=True)
class ClaimsChange:
    profile: str
    changed: tuple[tuple[str, str, str], ...]
    """the profile's config fields whose values differ: (field, before, now); a field only one of them recorded
    (added to the code between them) is left out"""
    shares: tuple[tuple[str, float | None, float | None], ...]
    """per env: the share of auto-tuning's epochs with N_e at a bound, before and now (None: no such runs)"""
    rows: tuple[tuple[Claim, Claim], ...]
    """each claim, before and now"""


def _configs(catalog: Catalog, profile: str) -> dict[str, dict]:
    """A config per env: the first COMPLETE run's of its confirmation study, else of a TPE study, else of its
    sensitivity study (E5 runs first in a rerun of the plan)."""
    found: dict[str, dict] = {}
    for kind in ("confirm", "tpe", "sensitivity"):
        for curricula in (False, True):
            for env, refs in catalog.harness_studies(profile, kind, curricula).items():
                run = None if env in found else \
                    next((run for ref in refs for run in ref.complete if run.config is not None), None)
                if run is not None:
                    found[env] = run.config
    return found


def _shown(value) -> str:
    return f"{value:,}" if isinstance(value, int) and not isinstance(value, bool) else \
        str(tuple(value)) if isinstance(value, list) else str(value)


def gather_claims_change(before: Catalog, catalog: Catalog, profile: str, now: ClaimsTable) -> ClaimsChange:
    """`now` (gather_claims of `catalog`) beside the claims of `before`, the profile's fields that changed
    between the two (compared env by env) and the share of auto-tuned epochs at a bound in each."""
    old, new = _configs(before, profile), _configs(catalog, profile)
    changed = {}
    for env in (env for env in new if env in old):
        for name in sorted((set(old[env]) & set(new[env])) - RUN_FIELDS):
            if old[env][name] != new[env][name]:
                changed.setdefault(name, (_shown(old[env][name]), _shown(new[env][name])))
    then = gather_claims(before, profile)
    shares_before, shares_now = dict(then.at_bound), dict(now.at_bound)
    return ClaimsChange(profile, tuple((name, *values) for name, values in changed.items()),
                        tuple((env, shares_before.get(env), shares_now.get(env))
                              for env in dict.fromkeys([*shares_before, *shares_now])),
                        tuple(zip(then.claims, now.claims)))
