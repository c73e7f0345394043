"""Pretrained VAEs kept on disk, so that runs which would pretrain the same VAE do it once.

Pretraining draws only from its own streams, seeded by config.pretrain_seed (vae_seed, else the run's
seed), and the run's streams start afresh after it. So every run with the same env, pretraining seed
and VAE settings pretrains the same VAE: every trial of a TPE search (they share vae_seed), every method
of a confirmation seed, a retried trial. The cache holds what pretraining leaves behind, the VAE's
weights and Adam state and its held-out L, and a run which finds it goes on bit for bit as if it had
pretrained itself (a test compares whole runs).

One file per key, written atomically (rig.checkpoint.write_atomically), loaded with `torch.load(weights_only=True)`
(tensors and plain values only, never pickled objects). A file lock per key makes a run wait while
another computes the same entry, rather than computing it twice. An unreadable file is recomputed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import filelock
import torch

from rig.checkpoint import write_atomically
from rig.config import TrainConfig
from rig.vae import ElboTerms

FORMAT = 4
"""bumped whenever what pretraining does or what an entry holds changes, so old entries are not used"""

KEY_FIELDS = ("pretrain_seed", "max_path_length", "threads", "device", "latent_dim", "beta", "elbo_convention", "vae_lr",
              "vae_pretrain_images", "vae_pretrain_epochs", "vae_pretrain_batch_size", "vae_fast")
"""the config fields pretraining depends on (besides the first stage's env); threads, since the number of
threads can change the order of a sum and so the last bits"""


@dataclass(frozen=True)
class Pretrained:
    """The state a run is in right after pretraining its VAE."""

    trainer: dict
    """VAETrainer.state_dict(): the VAE and its Adam"""
    terms: ElboTerms
    """held-out L of the pretrained VAE"""


def key(config: TrainConfig, env_name: str) -> str:
    values = {name: getattr(config, name) for name in KEY_FIELDS}
    values.update(env=env_name, torch=torch.__version__, format=FORMAT)
    if config.vae_bf16:  # named only when set, so that the float32 entries stored before it keep their keys
        values["vae_bf16"] = True
    return hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()[:24]


class PretrainCache:
    """A folder of pretrained VAEs that every worker of a study (and every machine sharing it) reads."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)

    def lock(self, entry: str) -> filelock.FileLock:
        """Held while an entry is looked up and, if missing, computed and stored."""
        self.folder.mkdir(parents=True, exist_ok=True)
        return filelock.FileLock(self.folder / f"{entry}.lock")

    def load(self, entry: str) -> Pretrained | None:
        path = self.folder / f"{entry}.pt"
        if not path.exists():
            return None
        try:
            saved = torch.load(path, weights_only=True)
            return Pretrained(trainer=saved["trainer"], terms=ElboTerms(**saved["terms"]))
        except Exception:  # noqa: BLE001 - truncated, foreign or old: recomputed and replaced
            return None

    def store(self, entry: str, pretrained: Pretrained) -> None:
        write_atomically({"trainer": pretrained.trainer, "terms": dataclasses.asdict(pretrained.terms)},
                         self.folder / f"{entry}.pt")
