"""A run's whole state at the end of an epoch (`TrainerState`) and its file (`save`, `load`); a finished run's
networks (`RunWeights`) and theirs (`save_weights`, `load_weights`).

The file is `torch.save` of tensors and plain values only (dicts, lists, strings, numbers; numpy
generator states as JSON text), so it loads with `torch.load(weights_only=True)`: reading a checkpoint
never runs code from it. It is written whole to a temporary file beside its place and renamed there,
so a run killed mid-write (kill -9 included) leaves the previous checkpoint, never half of one.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

import torch

from rig.errors import one_line

FORMAT = 2
"""the layout of the file; a file of another layout is refused"""
TMP_SUFFIX = ".tmp"
"""of the temporary file a checkpoint is written to before it is renamed into place"""


class CheckpointError(ValueError):
    """A checkpoint that cannot be read, or that another run's settings wrote; the message is one line."""


@dataclass(frozen=True)
class TrainerState:
    """What a run needs to continue after its last finished epoch exactly as if it had not stopped."""

    config: dict
    """the TrainConfig of the run that saved it (dataclasses.asdict)"""
    pretrain: dict
    """the ElboTerms of the pretrained VAE"""
    history: list[dict]
    """per finished epoch: EpochStats.row() with its positions and goal_positions as tensors"""
    vae: dict
    """VAETrainer.state_dict(): the VAE and its Adam"""
    sac: dict
    """SAC.state_dict(): policy, twin Q, target Q, temperature and their three Adams"""
    buffer: dict
    """LatentReplayBuffer.state_dict(): transitions, bookkeeping and its draw stream"""
    rng: dict
    """torch's generator (and the CUDA device's), the goal stream's and both envs' numpy generators (JSON)"""

    @property
    def epochs_done(self) -> int:
        return len(self.history)


@dataclass(frozen=True)
class RunWeights:
    """A run's networks after its last epoch, what a replay of its policy loads: a few MB (the VAE's 1.5), where a
    TrainerState also holds the optimisers, the replay buffer and the random streams."""

    config: dict
    """the TrainConfig of the run (dataclasses.asdict): the networks' sizes, env and settings"""
    epochs_done: int
    """the epochs trained"""
    vae: dict
    """ConvVAE.state_dict()"""
    policy: dict
    """the SAC policy's state_dict()"""
    q: dict
    """the twin Q-networks' state_dict() (one batched module)"""
    q_target: dict
    """the target twin Q-networks' state_dict()"""


def save(state: TrainerState, path: Path) -> None:
    """Writes `state` to `path` atomically (see write_atomically)."""
    write_atomically({"format": FORMAT, **dataclasses.asdict(state)}, path)


def save_weights(weights: RunWeights, path: Path) -> None:
    """Writes `weights` to `path` atomically, in the checkpoint's format."""
    write_atomically({"format": FORMAT, **dataclasses.asdict(weights)}, path)


def write_atomically(contents: dict, path: Path) -> None:
    """`torch.save` of tensors and plain values to a temporary file in `path`'s folder, then os.replace."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}{TMP_SUFFIX}")
    try:
        with tmp.open("wb") as handle:
            torch.save(contents, handle)
            handle.flush()
            os.fsync(handle.fileno())  # on disk before the rename, so a power cut cannot leave an empty file
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def delete(path: Path) -> None:
    """Removes the checkpoint and any temporary file a writer killed mid-write left beside it."""
    path = Path(path)
    for leftover in path.parent.glob(f".{path.name}.*{TMP_SUFFIX}"):
        leftover.unlink(missing_ok=True)
    path.unlink(missing_ok=True)


def load(path: Path) -> TrainerState:
    """The state in `path`, tensors on the CPU; CheckpointError with one line if it cannot be read."""
    return _load(path, TrainerState, "checkpoint")


def load_weights(path: Path) -> RunWeights:
    """The weights in `path`, tensors on the CPU; CheckpointError with one line if they cannot be read."""
    return _load(path, RunWeights, "weights file")


def _load(path: Path, kind: type, what: str):
    try:
        stored = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001 - truncated, not a zip, a pickle weights_only refuses, unreadable
        raise CheckpointError(f"{what} {str(path)!r} cannot be read: {one_line(error)}") from None
    fields = {f.name for f in dataclasses.fields(kind)}
    if not isinstance(stored, dict) or stored.get("format") != FORMAT or set(stored) != fields | {"format"}:
        raise CheckpointError(f"{what} {str(path)!r} is not a rig {what} of format {FORMAT}")
    del stored["format"]
    return kind(**stored)
