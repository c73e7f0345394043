"""A run's output folder: config.json, epochs.csv (a row per epoch) and trajectories.npz.

Each epoch is written as it ends, so a run that stops (NaN, Ctrl-C) keeps every finished epoch.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from rig.config import TrainConfig
from rig.trainer import EpochStats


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


class RunWriter:
    """The trainer callback that writes the run folder."""

    def __init__(self, out: Path, config: TrainConfig):
        self.out = ensure_writable(Path(out))
        (self.out / "config.json").write_text(config.to_json() + "\n")
        self.csv_path = self.out / "epochs.csv"
        self.csv_path.unlink(missing_ok=True)
        (self.out / "trajectories.npz").unlink(missing_ok=True)
        self._positions: list[np.ndarray] = []
        self._goals: list[np.ndarray] = []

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
        os.replace(tmp, self.out / "trajectories.npz")
