"""The paper's rule (Algorithm 1, line 2): N_e, N_b and N_theta from the previous epoch's -beta-ELBO.

    N_e(i) = N_theta(i) = clip(int(xi * L(i-1)), lo, hi)
    N_b(i)              = clip(int(xi * L(i-1) * l), lo_b, hi_b)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rig.config import TrainConfig


@dataclass(frozen=True)
class Counts:
    n_e: int
    """exploration env steps this epoch"""
    n_b: int
    """replay-buffer capacity in transitions"""
    n_theta: int
    """SAC gradient updates this epoch"""


def autotune_counts(neg_elbo: float, xi: float, path_length: int,
                    bounds: tuple[int, int], buffer_bounds: tuple[int, int]) -> Counts:
    """The counts for an epoch from L = -beta-ELBO measured at the end of the one before."""
    if not math.isfinite(neg_elbo):
        raise ValueError(f"-beta-ELBO must be finite, got {neg_elbo}")
    n = min(max(int(xi * neg_elbo), bounds[0]), bounds[1])
    n_b = min(max(int(xi * neg_elbo * path_length), buffer_bounds[0]), buffer_bounds[1])
    return Counts(n_e=n, n_b=n_b, n_theta=n)


def epoch_counts(config: TrainConfig, previous_neg_elbo: float | None) -> Counts:
    """Fixed mode, and autotune before its first measurement, use the configured counts."""
    if config.mode == "fixed" or previous_neg_elbo is None:
        return Counts(n_e=config.n_e, n_b=config.n_b, n_theta=config.n_theta)
    return autotune_counts(previous_neg_elbo, config.xi, config.max_path_length,
                           (config.n_min, config.n_max), (config.n_b_min, config.n_b_max))
