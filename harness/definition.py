"""A study's definition (`studies/<env>.py`, loaded there and handed down) and how a profile scales it.

Everything here is in the paper's units; `count_scale` and `epoch_scale` turn the paper's counts
into a profile's, read from the profile's own values so that no scale is written twice.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from rig.config import TrainConfig, make_config

Mode = Literal["fixed", "autotune"]

TPE_METHODS: dict[Mode, str] = {"fixed": "tpe-fixed", "autotune": "tpe-autotune"}
"""the method user attribute of the trials of the two TPE studies"""
OPTUNA_BEST = {"fixed": "optuna-best-fixed", "autotune": "optuna-best-xi"}
"""the confirmation runs of each TPE study's best trial"""
GIVEN = {"fixed": "given-fixed", "autotune": "given-xi"}
"""the confirmation runs of a definition's given values (`StudyDefinition.given`)"""
PBT_METHOD = "pbt"
"""the members of a population-based training run over the fixed counts (harness.pbt)"""
PBT_BEST = "pbt-best"
"""the confirmation runs of the PBT study's best member: its lineage's counts of every epoch, replayed"""
PAPER_COUNTS = "paper-counts"
"""the sensitivity runs (E5) of the paper's Optuna-selected fixed counts of the env (its PaperResult.counts)"""
DEFAULT_COUNTS = "default-counts"
"""the sensitivity runs (E5) of the paper's default fixed counts (DEFAULT_FIXED), for an env the paper selected none
for (a user's env, the curricula)"""
COMMON_XI = "common-xi"
"""the confirmation runs of the one xi that C7's rule picks for every env of E2 (harness.common_xi)"""
REPEATS = {"fixed": "tpe-fixed-repeat", "autotune": "tpe-autotune-repeat"}
"""the reruns of a TPE study's best trials at fresh seeds (`study --reevaluate K`, harness.reevaluate)"""
REEVALUATED_BEST = {"fixed": "reevaluated-best-fixed", "autotune": "reevaluated-best-xi"}
"""the confirmation runs of each TPE study's re-evaluated pick (`confirm --reevaluated`)"""


@dataclass(frozen=True)
class Counts:
    """Fixed-mode counts in the paper's units."""

    n_e: int
    """exploration env steps per epoch"""
    n_b: int
    """replay-buffer capacity in transitions"""
    n_theta: int
    """gradient updates per epoch"""


DEFAULT_FIXED = Counts(n_e=TrainConfig.n_e, n_b=TrainConfig.n_b, n_theta=TrainConfig.n_theta)
"""the paper's default fixed counts, TrainConfig's: 3,000, 300,000, 3,000"""


@dataclass(frozen=True)
class Baseline:
    """A fixed-mode method of the confirmation or sensitivity runs with hand-picked counts."""

    name: str
    """the method user attribute of its trials, e.g. 'limited-buffer'"""
    counts: Counts
    """its counts in the paper's units"""


@dataclass(frozen=True)
class PaperResult:
    """The paper's Optuna-best values for an env (Huang et al. 2021, section V), for the report table."""

    xi: float
    """best auto-tuning scale"""
    counts: Counts
    """best fixed counts"""


LIMITED_BASELINES = (
    Baseline("limited-exploration", Counts(n_e=100, n_b=300_000, n_theta=6000)),
    Baseline("limited-buffer", Counts(n_e=6000, n_b=3000, n_theta=6000)),
    Baseline("limited-updates", Counts(n_e=6000, n_b=300_000, n_theta=100)),
)


@dataclass(frozen=True)
class StudyDefinition:
    """What the harness runs for one env: the searches of experiment E2 and its confirmation runs."""

    env: str
    """short env name (see rig.envs); the file is studies/<env>.py"""
    paper: PaperResult | None = None
    """the paper's Optuna results for this env, or None where the paper has none (report only)"""
    n_e: tuple[int, int] = (100, 6000)
    """fixed-mode search range of N_e (log scale, paper units)"""
    n_b: tuple[int, int] = (3000, 300_000)
    """fixed-mode search range of N_b (log scale, paper units)"""
    n_theta: tuple[int, int] = (100, 6000)
    """fixed-mode search range of N_theta (log scale, paper units)"""
    xi: tuple[float, float] = (0.1, 2.0)
    """autotune-mode search range of xi (log scale; the same at every profile: the rule scales its counts)"""
    trials: int = 40
    """trials per TPE study, COMPLETE and PRUNED ones together"""
    epochs: int = 50
    """training epochs in the paper's units (the profile scales them)"""
    objective_epochs: int = 3
    """the objective is the mean eval image distance over this many last epochs"""
    seed: int = 0
    """TPE trial k trains with seed + k; worker j's sampler is seeded with seed + j"""
    baselines: tuple[Baseline, ...] = LIMITED_BASELINES
    """fixed-count methods of the confirmation runs"""
    given: PaperResult | None = None
    """values the confirmation runs take instead of the TPE studies' best, which then need not exist
    (the curricula of E4 compare the paper's xi with fixed counts)"""
    confirm_seeds: tuple[int, ...] = tuple(range(1000, 1010))
    """seeds of the confirmation runs: fresh ones, so that the best values are not confirmed on the
    very seeds that selected them"""
    reevaluate_seeds: tuple[int, ...] = (2000, 2001, 2002)
    """seeds at which `study --reevaluate K` reruns a search's K best trials: apart from the TPE trials' and the
    confirmation's, so that neither the pick nor its confirmation reuses the seeds that selected it"""

    def __post_init__(self):
        for name in ("n_e", "n_b", "n_theta", "xi"):
            low, high = getattr(self, name)
            if not 0 < low <= high:
                raise ValueError(f"studies/{self.env}.py: {name} must be a range 0 < low <= high, got {low, high}")
        if self.trials < 1 or self.epochs < 1 or self.objective_epochs < 1 or not self.confirm_seeds:
            raise ValueError(f"studies/{self.env}.py: trials, epochs, objective_epochs and confirm_seeds must be >= 1")
        if not self.reevaluate_seeds or set(self.reevaluate_seeds) & set(self.confirm_seeds):
            raise ValueError(f"studies/{self.env}.py: reevaluate_seeds must be some seeds, none of confirm_seeds")

    def check_reevaluate(self, k: int, budget: int) -> None:
        """ValueError (one line) where `study --reevaluate k` cannot follow a search of `budget` trials: more trials
        than the search has, or reruns at seeds that the search's trials train with (harness.reevaluate)."""
        if k > budget:
            raise ValueError(f"--reevaluate {k}: the search has {budget} trials, fewer than the {k} to rerun")
        searched = range(self.seed, self.seed + budget)
        shared = sorted(set(self.reevaluate_seeds) & set(searched))
        if shared:
            raise ValueError(f"--reevaluate: the reruns' seeds {shared} (reevaluate_seeds of studies/{self.env}.py) "
                             f"are among the search's trials' seeds, {searched.start}-{searched.stop - 1}")


def sensitivity_methods(definition: StudyDefinition) -> tuple[Baseline, ...]:
    """E5's methods, at the same seeds: the paper's selected counts of the env (its default counts where it has
    none), then the three limited baselines."""
    reference = Baseline(PAPER_COUNTS, definition.paper.counts) if definition.paper else \
        Baseline(DEFAULT_COUNTS, DEFAULT_FIXED)
    return reference, *LIMITED_BASELINES


def count_scale(profile: str) -> float:
    """The profile's scale of every count (paper 1, quick 1/10, smoke 1/60): its config's count_scale."""
    return make_config(profile).count_scale


def epoch_scale(profile: str) -> float:
    """The profile's epochs over the paper's."""
    return make_config(profile).epochs / TrainConfig().epochs


def scaled_counts(counts: Counts, profile: str) -> dict[str, int]:
    """Paper-unit counts as the profile's config fields; N_b keeps at least one episode."""
    scale, base = count_scale(profile), make_config(profile)
    return {"n_e": max(1, round(counts.n_e * scale)),
            "n_b": max(base.max_path_length, round(counts.n_b * scale)),
            "n_theta": max(1, round(counts.n_theta * scale))}


def scaled_epochs(definition: StudyDefinition, profile: str) -> int:
    return max(1, round(definition.epochs * epoch_scale(profile)))
