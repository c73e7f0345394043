"""RIG-SAC with auto-tuning of N_e, N_b and N_theta from the VAE's negative beta-ELBO."""

from rig import envs  # noqa: F401  (registers the gymnasium ids)
