"""C7's rule: one xi for every env of E2, picked from their TPE studies over xi by a rule fixed before any
confirmation runs it; and the leave-one-env-out check of whether the rule transfers to an env it did not see.

An env's TPE trials (one seed each, all on one VAE) are noisy; a least-squares quadratic in log xi smooths them into
a curve of the final image distance against xi (log xi: TPE samples xi on a log scale, and the rule's counts are
proportional to xi). Each curve is divided by its own lowest value over its searched range, so that an env of larger
distances weighs no more than another, and the common xi minimises the mean of these ratios over the envs: the mean
regret, on a log grid over the range that every env searched. The confirmation (`rig-autotune confirm
--common-xi-from`) and the report's claim C7 read the stored trials through harness.records and apply the same code,
so the xi the confirmation runs is the one the report names.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Sequence

import numpy as np
from numpy.polynomial import Polynomial

from harness.plan import study_name
from harness.records import PAPER_ENVS, Catalog, open_catalog

GRID_POINTS = 401
"""the xi values the rule compares, log-spaced over a range"""
RULE = ("each E2 env's TPE trials over ξ smoothed by a least-squares quadratic in log ξ and divided by the curve's "
        "lowest value in its searched range; the common ξ minimises the mean of these over the four envs (the mean "
        f"regret), on a log grid of {GRID_POINTS} points over the range all four searched")
"""the rule in words, for REPORT.md"""


@dataclass(frozen=True)
class XiCurve:
    """An env's TPE trials over xi and their smoothed curve."""

    env: str
    xi: tuple[float, ...]
    """each COMPLETE trial's xi"""
    values: tuple[float, ...]
    """each one's objective, the final image distance"""
    xi_range: tuple[float, float]
    """the range its study searched"""

    @cached_property
    def _fit(self) -> Polynomial:
        if len(set(self.xi)) < 3:
            raise ValueError(f"{self.env}: a quadratic in log xi needs trials at 3 values of xi or more, its study "
                             f"has {len(set(self.xi))}")
        return Polynomial.fit(np.log(self.xi), self.values, 2)

    def smoothed(self, xi) -> np.ndarray:
        return self._fit(np.log(xi))

    @cached_property
    def lowest(self) -> tuple[float, float]:
        """(xi, smoothed distance) where the smoothed curve is lowest in the searched range."""
        grid = log_grid(self.xi_range)
        values = self.smoothed(grid)
        at = int(np.argmin(values))
        if values[at] <= 0:
            raise ValueError(f"{self.env}: the smoothed distance falls to {values[at]:.3g} at xi {grid[at]:.3g}")
        return float(grid[at]), float(values[at])

    def regret(self, xi) -> np.ndarray:
        """What `xi` costs this env: its smoothed distance there over the curve's lowest, less 1."""
        return self.smoothed(xi) / self.lowest[1] - 1


@dataclass(frozen=True)
class Transfer:
    """The leave-one-env-out check of one env."""

    env: str
    """the env left out"""
    xi: float
    """the common xi of the other envs"""
    regret: float
    """the env's regret at that xi"""


def log_grid(xi_range: tuple[float, float]) -> np.ndarray:
    return np.geomspace(*xi_range, GRID_POINTS)


def common_xi(curves: Sequence[XiCurve]) -> float:
    """The xi of the least mean regret over `curves`, on a log grid over the range that all of them searched."""
    low, high = max(c.xi_range[0] for c in curves), min(c.xi_range[1] for c in curves)
    if low > high:
        raise ValueError(f"the xi ranges of {', '.join(c.env for c in curves)} have no xi in common")
    grid = log_grid((low, high))
    return float(grid[np.argmin(np.mean([c.regret(grid) for c in curves], axis=0))])


def leave_one_out(curves: Sequence[XiCurve]) -> tuple[Transfer, ...]:
    """Each env's regret at the common xi of the others: how well the rule picks for an env it did not see."""
    transfers = []
    for curve in curves:
        xi = common_xi([other for other in curves if other is not curve])
        transfers.append(Transfer(curve.env, xi, float(curve.regret(xi))))
    return tuple(transfers)


def stored_curves(catalog: Catalog, profile: str) -> tuple[XiCurve, ...]:
    """The curve of each E2 env's TPE study over xi at `profile`, in the paper's order; ValueError naming the studies
    missing or short of their budgets."""
    studies = catalog.harness_studies(profile, "tpe", False)
    curves, missing = [], []
    for env in PAPER_ENVS:
        ref = next((r for r in studies.get(env, ()) if r.plan.mode == "autotune"), None)
        done = len(ref.complete) + ref.pruned if ref else 0
        if ref is None or done < ref.plan.budget:
            missing.append(f"`{study_name(env, 'autotune', profile)}`" +
                           (f" ({done} of {ref.plan.budget} trials done)" if ref else ""))
            continue
        curves.append(XiCurve(env, tuple(r.params["xi"] for r in ref.complete), tuple(r.value for r in ref.complete),
                              ref.plan.xi))
    if missing:
        problems = "".join(f"; {problem}" for problem in catalog.problems)
        raise ValueError(f"the common ξ needs the finished TPE study over ξ of every E2 env; missing: "
                         f"{', '.join(missing)}{problems}")
    return tuple(curves)


def stored_common_xi(storages: Sequence[str], profile: str) -> float:
    """The common xi from the TPE studies in `storages` (SQLite files, or storage URLs, told by their `://`)."""
    catalog = open_catalog([s for s in storages if "://" not in s], [s for s in storages if "://" in s])
    return common_xi(stored_curves(catalog, profile))
