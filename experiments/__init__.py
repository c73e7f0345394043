"""Experiments that are not RIG-SAC runs: `elbo_diversity` (E1, does -beta-ELBO track image diversity?).

They store their results in Optuna storages like the harness's studies, so `reports` reads them the
same way.
"""
