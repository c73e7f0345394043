"""A run's output folder: config.json, epochs.csv (a row per epoch) and trajectories.npz; the TensorBoard event
files (rig.tensorboard_log); at each video epoch video-epoch-N.webp and goals-epoch-N.png (rig.video); checkpoint.pt,
the run's whole state after its last epoch (rig.checkpoint: what `train --resume` continues from, removed once the
run ends); weights.pt once it has ended (rig.checkpoint.RunWeights: its policy, Q-networks and VAE).

Each epoch is written as it ends, so a run that stops (NaN, Ctrl-C, kill -9) keeps every finished epoch. No run
writes over another: `open_run` refuses a folder that holds a run unless told to resume it or to replace it.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Iterable

import numpy as np

from rig.checkpoint import TrainerState, delete, load
from rig.config import TrainConfig
from rig.tensorboard_log import EVENTS, TensorBoardLog
from rig.trainer import EpochStats, check_resumable, epochs_of
from rig.video import STRIP_SUFFIX, VIDEO_SUFFIX, png, strip_name, video_name

CONFIG, EPOCHS, TRAJECTORIES, CHECKPOINT, WEIGHTS = ("config.json", "epochs.csv", "trajectories.npz", "checkpoint.pt",
                                                     "weights.pt")
"""the files of a run folder"""
SERIES_FILES = (EVENTS, f"video-epoch-*{VIDEO_SUFFIX}", f"goals-epoch-*{STRIP_SUFFIX}")
"""the patterns of its files of which it has one, or one per video epoch"""


def ensure_writable(out: Path) -> Path:
    """Creates `out` if needed; raises ValueError with one clear line if it cannot be written."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as error:
        raise ValueError(f"cannot write to --out {str(out)!r}: {error.strerror or error}") from None
    return out


def open_run(out: Path, config: TrainConfig, resume: bool = False,
             overwrite: bool = False) -> tuple[RunWriter, TrainerState | None]:
    """The writer of run folder `out` for the run of `config`, and with `resume` the state that it continues from.
    ValueError with one line, before anything is written, where `out` holds a run and neither `resume` (a stopped
    run of these settings) nor `overwrite` (any run, whose files are then removed) is given, or holds nothing to
    resume."""
    out = Path(out)
    if resume and overwrite:
        raise ValueError("--resume continues the run in --out, --overwrite replaces it: give one of them")
    finished = (out / WEIGHTS).exists()
    state = None
    if resume:
        if finished or not (out / CHECKPOINT).exists():
            held = "a finished run" if finished else "no stopped run's checkpoint"
            raise ValueError(f"--resume: {str(out)!r} holds {held}; nothing to continue")
        state = load(out / CHECKPOINT)
        try:
            check_resumable(config, state)
        except ValueError as error:
            raise ValueError(f"--resume: {str(out)!r} holds a different run: {error}") from None
    elif (out / CONFIG).exists() and not overwrite:
        held = "a finished run" if finished else f"a run stopped after {_rows(out / EPOCHS)} epoch(s)"
        raise ValueError(f"--out {str(out)!r} holds {held}; --resume continues a stopped run of the same settings, "
                         "--overwrite replaces it")
    elif overwrite:
        delete(out / CHECKPOINT)
        for name in (CONFIG, EPOCHS, TRAJECTORIES, WEIGHTS):
            (out / name).unlink(missing_ok=True)
        for pattern in SERIES_FILES:
            for path in out.glob(pattern):
                path.unlink()
    return RunWriter(out, config, epochs_of(state) if state else ()), state


def _rows(path: Path) -> int:
    return max(0, len(path.read_text().splitlines()) - 1) if path.exists() else 0


class RunWriter:
    """The trainer callback that writes the run folder, starting with the `done` epochs of a run resumed."""

    def __init__(self, out: Path, config: TrainConfig, done: Iterable[EpochStats] = ()):
        self.out = ensure_writable(Path(out))
        self.checkpoint, self.weights = self.out / CHECKPOINT, self.out / WEIGHTS
        (self.out / CONFIG).write_text(config.to_json() + "\n")
        self.csv_path = self.out / EPOCHS
        self.csv_path.unlink(missing_ok=True)
        (self.out / TRAJECTORIES).unlink(missing_ok=True)
        self._positions: list[np.ndarray] = []
        self._goals: list[np.ndarray] = []
        self.board = TensorBoardLog(self.out)
        for stats in done:  # rewritten from the checkpoint: a run killed after its save kept one row fewer
            self(stats)

    def __call__(self, stats: EpochStats) -> None:
        row = stats.row()
        new = not self.csv_path.exists()
        with self.csv_path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(row)
        self._positions.append(stats.positions)
        self._goals.append(stats.goal_positions)
        # Written whole and renamed into place, so a reader never sees half a file.
        tmp = self.out / "trajectories.tmp.npz"
        np.savez_compressed(tmp, positions=np.stack(self._positions), goal_positions=np.stack(self._goals))
        os.replace(tmp, self.out / TRAJECTORIES)
        if stats.rollouts is not None:
            (self.out / video_name(stats.epoch)).write_bytes(stats.rollouts.video)
            (self.out / strip_name(stats.epoch)).write_bytes(png(stats.rollouts.strip()))
        self.board(stats)

    def finished(self) -> None:
        """The run has ended and saved its weights: its checkpoint (the buffer's frames, up to hundreds of MB) goes,
        and its event files are closed."""
        delete(self.checkpoint)
        self.board.close()
