"""What the auto-tune rule will do before a run spends hours on it: L after the VAE's pretraining, the
counts that a few xi values give from it, and how much of the xi search range the clips decide.

Where most of the range is clipped, a TPE study over xi searches mostly the bounds (N_e at its floor
is the "limited exploration" baseline): the -ELBO's units or the bounds do not fit the env.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rig.autotune import EpochCounts, autotune_counts
from rig.config import TrainConfig
from rig.trainer import pretrain
from rig.vae import ElboTerms


@dataclass(frozen=True)
class CalibrationRow:
    xi: float
    """the scale"""
    counts: EpochCounts
    """the counts the rule gives from the pretrained L"""
    clipped: bool
    """N_e (and so N_theta) sits at one of its bounds"""


@dataclass(frozen=True)
class Calibration:
    config: TrainConfig
    """the run's config (profile, env, convention, bounds, count scale)"""
    pretrain: ElboTerms
    """held-out L of the pretrained VAE and its terms"""
    rows: tuple[CalibrationRow, ...]
    """one per xi asked for"""
    xi_range: tuple[float, float]
    """the search range of xi"""
    clipped_share: float
    """the share of xi_range (log scale, as TPE samples it) in which N_e sits at a bound"""

    @property
    def mostly_clipped(self) -> bool:
        return self.clipped_share > 0.5


def clipped_share(neg_elbo: float, config: TrainConfig, xi_range: tuple[float, float]) -> float:
    """The log-scale share of xi_range (low < high) where xi * L * s is below n_min or above n_max."""
    scaled = neg_elbo * config.count_scale
    if scaled <= 0:
        return 1.0
    low, high = (math.log(x) for x in xi_range)
    floor, ceiling = math.log(config.n_min / scaled), math.log(config.n_max / scaled)
    below = max(0.0, min(floor, high) - low)
    above = max(0.0, high - max(ceiling, low))
    return (below + above) / (high - low)


def calibrate(config: TrainConfig, xis: tuple[float, ...], xi_range: tuple[float, float] = (0.1, 2.0)) -> Calibration:
    """Pretrains the VAE as `train(config)` would and applies the rule to its L for each xi."""
    terms = pretrain(config)
    rows = []
    for xi in xis:
        counts = autotune_counts(terms.neg_elbo, xi, config.max_path_length, (config.n_min, config.n_max),
                                 (config.n_b_min, config.n_b_max), config.count_scale)
        rows.append(CalibrationRow(xi=xi, counts=counts, clipped=counts.n_e in (config.n_min, config.n_max)))
    return Calibration(config=config, pretrain=terms, rows=tuple(rows), xi_range=xi_range,
                       clipped_share=clipped_share(terms.neg_elbo, config, xi_range))
