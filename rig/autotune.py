"""The paper's rule (Algorithm 1, line 2): N_e, N_b and N_theta from the previous epoch's -beta-ELBO.

As the reference code computes it (rlkit_autotune's batch_rl_algorithm.py and obs_dict_replay_buffer.py),
with s the profile's count scale (paper 1, quick 0.05) so that one xi means the same at every profile:

    N_theta(i) = clip(int(xi * L(i-1) * s), lo, hi)
    N_e(i)     = clip(1 + int(xi * L(i-1) * s), lo, hi)
    N_b(i)     = clip(int(l * xi * L(i-1) * s), lo_b, hi_b)

Each count is clipped on its own, so where the lower clip binds N_b can be below l * N_e (xi * L * s =
50 gives N_e = 100 but N_b = 2500 at the paper's bounds): the reference does the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rig.config import TrainConfig


@dataclass(frozen=True)
class EpochCounts:
    """The counts one epoch runs with, in the profile's units (harness.definition.Counts holds the paper's)."""

    n_e: int
    """exploration env steps this epoch"""
    n_b: int
    """replay-buffer capacity in transitions"""
    n_theta: int
    """SAC gradient updates this epoch"""


def autotune_counts(neg_elbo: float, xi: float, path_length: int, bounds: tuple[int, int],
                    buffer_bounds: tuple[int, int], count_scale: float = 1.0) -> EpochCounts:
    """The counts for an epoch from L = -beta-ELBO measured at the end of the one before."""
    if not math.isfinite(neg_elbo):
        raise ValueError(f"-beta-ELBO must be finite, got {neg_elbo}")
    scaled = xi * neg_elbo * count_scale

    def clip(value: int, limits: tuple[int, int]) -> int:
        return min(max(value, limits[0]), limits[1])

    return EpochCounts(n_e=clip(1 + int(scaled), bounds), n_b=clip(int(path_length * scaled), buffer_bounds),
                  n_theta=clip(int(scaled), bounds))


def epoch_counts(config: TrainConfig, epoch: int, previous_neg_elbo: float | None) -> EpochCounts:
    """The counts of epoch `epoch` (from 0): fixed mode's schedule entry, or its configured counts, as
    autotune's before its first measurement."""
    if config.schedule is not None:
        return EpochCounts(*config.schedule[epoch])
    if config.mode == "fixed" or previous_neg_elbo is None:
        return EpochCounts(n_e=config.n_e, n_b=config.n_b, n_theta=config.n_theta)
    return autotune_counts(previous_neg_elbo, config.xi, config.max_path_length, (config.n_min, config.n_max),
                           (config.n_b_min, config.n_b_max), config.count_scale)
