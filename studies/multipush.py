"""Experiment E2 on `multipush`: TPE over (N_e, N_b, N_theta) and over xi, then the confirmation runs."""

from harness.definition import Counts, PaperResult, StudyDefinition

STUDY = StudyDefinition(
    env="multipush",
    paper=PaperResult(xi=1.218, counts=Counts(n_e=5645, n_b=170937, n_theta=5978)),
)
