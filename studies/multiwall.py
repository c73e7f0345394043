"""Experiment E2 on `multiwall`: TPE over (N_e, N_b, N_theta) and over xi, then the confirmation runs."""

from harness.definition import Counts, PaperResult, StudyDefinition

STUDY = StudyDefinition(
    env="multiwall",
    paper=PaperResult(xi=0.763, counts=Counts(n_e=5770, n_b=279702, n_theta=5700)),
)
