"""What a study's command line chooses among: the objectives its trials minimise and the pruner that may stop
them early. Checked here without importing Optuna or torch, so that a bad choice is refused at once."""

from __future__ import annotations

from typing import Literal, get_args

from harness.definition import count_scale

OBJECTIVES: dict[str, str] = {
    "distance": "final image distance",
    "cost": "SAC gradient updates + env steps (paper units)",
    "cpu": "CPU seconds",
}
"""the objectives a study may minimise, with their names as the study stores them (metric names, which
optuna-dashboard shows): the mean eval image distance over the last epochs; the run's gradient updates
plus exploration env steps (warm-up and evaluation steps excluded) in the paper's units, i.e. the
profile's counts / count_scale, as N_e, N_b and N_theta are searched; the CPU seconds of the trial's
process (all its threads). Every one is minimised."""


def cost_value(name: str, cost: dict, profile: str) -> float:
    """Objective `name` (cost or cpu) of a run at `profile`, from its `cost` user attribute."""
    if name == "cost":
        return (cost["grad_updates"] + cost["env_steps"]) / count_scale(profile)
    return float(cost["cpu_s"])


Pruner = Literal["none", "median", "hyperband"]
PRUNERS: tuple[str, ...] = get_args(Pruner)
"""none (the default: every trial runs all its epochs, as the paper compares methods at equal budgets), or
Optuna's MedianPruner or HyperbandPruner on each epoch's image distance (settings: harness.plan)"""


def parse_objectives(text: str) -> tuple[str, ...]:
    """`distance`, or `distance,cost` / `distance,cpu` (a multi-objective study); ValueError otherwise.
    The distance comes first: confirm, the progress lines and the reports read it as values[0]."""
    names = tuple(name.strip() for name in text.split(","))
    costs = [name for name in OBJECTIVES if name != "distance"]
    if names[0] != "distance" or len(names) > 2 or not set(names[1:]) <= set(costs):
        raise ValueError(f"--objectives {text!r}: choose distance, or distance and one of {', '.join(costs)} "
                         f"(e.g. distance,cost)")
    return names


def check_pruner(pruner: str, objectives: tuple[str, ...]) -> None:
    """ValueError unless `pruner` (one of PRUNERS) can prune a study of `objectives`: Optuna keeps intermediate
    values, and prunes, in single-objective studies only."""
    if pruner != "none" and len(objectives) > 1:
        raise ValueError(f"--pruner {pruner}: a multi-objective study (--objectives {','.join(objectives)}) reports "
                         f"no intermediate values, so nothing could be pruned; leave --pruner out")
