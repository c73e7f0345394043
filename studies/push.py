"""Experiment E2 on `push`: TPE over (N_e, N_b, N_theta) and over xi, then the confirmation runs."""

from harness.definition import Counts, PaperResult, StudyDefinition

STUDY = StudyDefinition(
    env="push",
    paper=PaperResult(xi=1.142, counts=Counts(n_e=2852, n_b=154375, n_theta=2799)),
)
