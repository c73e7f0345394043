"""Experiment E4, robot: reach, then push, then multipush (switches at epochs 100 and 200), auto-tuning
at xi = 1 against the reference's fixed counts. `rig-autotune confirm` runs it directly: the given
values need no TPE study."""

from harness.definition import Counts, PaperResult, StudyDefinition

STUDY = StudyDefinition(
    env="robot-curriculum",
    epochs=300,
    given=PaperResult(xi=1.0, counts=Counts(n_e=3000, n_b=300_000, n_theta=3000)),
    baselines=(),
)
