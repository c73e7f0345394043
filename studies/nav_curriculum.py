"""Experiment E4, navigation: nowall, then multiwall, then multicolor (switches at epochs 50 and 100),
auto-tuning at the paper's xi against the reference's fixed counts. `rig-autotune confirm` runs it
directly: the given values need no TPE study."""

from harness.definition import Counts, PaperResult, StudyDefinition

STUDY = StudyDefinition(
    env="nav-curriculum",
    epochs=150,
    given=PaperResult(xi=0.608, counts=Counts(n_e=3000, n_b=300_000, n_theta=3000)),
    baselines=(),
)
