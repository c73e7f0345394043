"""Experiment E2 on `nowall`: TPE over (N_e, N_b, N_theta) and over xi, then the confirmation runs."""

from harness.definition import Counts, PaperResult, StudyDefinition

STUDY = StudyDefinition(
    env="nowall",
    paper=PaperResult(xi=0.608, counts=Counts(n_e=3432, n_b=182087, n_theta=2943)),
)
