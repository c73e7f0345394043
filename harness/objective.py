"""One trial: its config from the plan and the trial's parameters, the trainer, and what it records.

The objective is the mean evaluation image distance over the last `objective_epochs` (3) epochs: with
few evaluation episodes per epoch (10 in the paper, 5 in quick) the last epoch alone is noisy, and a
short window still measures where training ended rather than how fast it got there. A multi-objective
study (its plan's `objectives`, see harness.choices.OBJECTIVES) also minimises what the run cost.

Each trial records (user attributes): method, mode, seed, config (the resolved TrainConfig),
elbo_convention (the units of its -ELBO), worker (host:pid), cpu (rig.device.cpu_name: where its costs were
measured, which differ by 2.4x between CPUs of one name), pretrain (the ElboTerms of its pretrained
VAE: L after pretraining, what the rule sees first), series (a list per epochs.csv column, one
entry per epoch), cost (totals), and after an exception its error (the worker records it, whatever
raised); as intermediate values (single-objective studies) the image distance of every epoch; as artifacts the
evaluation trajectories (`trajectories.npz`, id in the user attribute trajectories_artifact) and, for each video
epoch of its config (the last, by default), its rollout video and goal strip (rig.video; ids by epoch in
video_artifacts and goal_strip_artifacts), which optuna-dashboard shows. Its epochs' scalars, video and strip also
go to TensorBoard event files in a folder of its own (rig.tensorboard_log).
Runs with the same env, pretraining seed and VAE settings share one pretrained VAE (rig.pretrain_cache),
kept in the artifact folder's `pretrained/` for every worker: a TPE search pretrains once (its plan's
vae_seed), a confirmation study once per seed.
A retried trial (its worker died, or was interrupted) resumes from the checkpoint its earlier attempt
saved after its last epoch; its series is then the whole run's, and resumed_from_epoch says where this
attempt began (0: from the start). Its cost's wall_s and cpu_s count this attempt only.
"""

from __future__ import annotations

import dataclasses
import io
import os
import socket
import tempfile
import time
from pathlib import Path

import numpy as np
import optuna
from optuna.artifacts import FileSystemArtifactStore, upload_artifact

from harness.choices import cost_value
from harness.definition import TPE_METHODS, Counts, scaled_counts
from harness.plan import StudyPlan
from rig.checkpoint import TrainerState
from rig.config import TrainConfig, make_config
from rig.device import cpu_name
from rig.pretrain_cache import PretrainCache
from rig.tensorboard_log import TensorBoardLog
from rig.trainer import EpochStats, epochs_of, train
from rig.video import Rollouts, png, strip_name, video_name

TRAJECTORIES = "trajectories.npz"


def _configure(trial: optuna.Trial, plan: StudyPlan, threads: int, device: str) -> TrainConfig:
    """The trial's config, with method, mode and seed recorded. Planned runs (confirm, retries) carry
    method, mode, seed and their parameters (a replayed PBT lineage its schedule too); a new TPE trial
    samples its parameters and trains with seed plan.seed + its number."""
    mode = trial.user_attrs.get("mode", plan.mode)
    seed = trial.user_attrs.get("seed", plan.seed + trial.number)
    trial.set_user_attr("method", trial.user_attrs.get("method", TPE_METHODS.get(plan.mode)))
    trial.set_user_attr("mode", mode)
    trial.set_user_attr("seed", seed)
    if mode == "fixed":
        counts = Counts(n_e=trial.suggest_int("N_e", *plan.n_e, log=True),
                        n_b=trial.suggest_int("N_b", *plan.n_b, log=True),
                        n_theta=trial.suggest_int("N_theta", *plan.n_theta, log=True))
        overrides = scaled_counts(counts, plan.profile)
        if "schedule" in trial.user_attrs:  # a PBT lineage replayed: every epoch's counts, in the paper's units
            overrides["schedule"] = tuple(tuple(scaled_counts(Counts(*epoch), plan.profile).values())
                                          for epoch in trial.user_attrs["schedule"])
    else:
        overrides = {"xi": trial.suggest_float("xi", *plan.xi, log=True)}
    return make_config(plan.profile, env=plan.env, mode=mode, seed=seed, epochs=plan.epochs, threads=threads,
                       device=device, sac_bf16=plan.bf16, vae_bf16=plan.bf16, vae_seed=plan.vae_seed, **overrides)


def run_trial(trial: optuna.Trial, plan: StudyPlan, artifacts: FileSystemArtifactStore, threads: int,
              device: str = "cpu", pretrain_cache: PretrainCache | None = None, checkpoint: Path | None = None,
              resume: TrainerState | None = None, weights: Path | None = None,
              tensorboard: Path | None = None) -> list[float]:
    """`pretrain_cache`: where pretrained VAEs are shared; `checkpoint`: the file the run's state is saved to
    after every epoch; `resume`: the state an earlier attempt of this trial saved, whose epochs open the
    recorded series (user attribute resumed_from_epoch: the first epoch this attempt trains); `weights`: the
    file the run's networks are saved to after its last epoch (rig.checkpoint.RunWeights); `tensorboard`: the
    folder of its event files."""
    config = _configure(trial, plan, threads, device)
    trial.set_user_attr("config", dataclasses.asdict(config))
    trial.set_user_attr("elbo_convention", config.elbo_convention)  # the units of every L the trial records
    trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")
    trial.set_user_attr("cpu", cpu_name())
    trial.set_user_attr("resumed_from_epoch", resume.epochs_done if resume else 0)
    recorder = Recorder(trial, intermediate=len(plan.objectives) == 1, tensorboard=tensorboard)
    wall, cpu = time.perf_counter(), time.process_time()

    def save():
        recorder.save(artifacts, wall_s=time.perf_counter() - wall, cpu_s=time.process_time() - cpu)

    try:
        for stats in epochs_of(resume) if resume else ():  # the pruner may stop a retry on its earlier epochs
            recorder(stats)
        result = train(config, recorder, pretrain_cache, checkpoint, resume, weights)
    except Exception:  # pruned, NaN, out of memory, ...: the epochs done are kept; the worker records why
        save()
        raise
    # Not saved on KeyboardInterrupt: the trial is requeued, and its retry must not inherit a partial series.
    save()
    trial.set_user_attr("pretrain", dataclasses.asdict(result.pretrain))
    return objective_values(plan, recorder.series()["image_distance"], recorder.cost)


def objective(image_distances: list[float], last: int) -> float:
    return float(np.mean(image_distances[-last:]))


def objective_values(plan: StudyPlan, image_distances: list[float], cost: dict) -> list[float]:
    """The trial's values, one per objective of the plan, in its order."""
    return [objective(image_distances, plan.objective_epochs) if name == "distance" else
            cost_value(name, cost, plan.profile) for name in plan.objectives]


class Recorder:
    """The trainer callback: intermediate values and TensorBoard's events every epoch (`tensorboard`: their folder),
    the rest when the trial ends."""

    def __init__(self, trial: optuna.Trial, intermediate: bool, tensorboard: Path | None = None):
        self.trial = trial
        self.intermediate = intermediate
        self.rows: list[dict] = []
        self.positions: list[np.ndarray] = []
        self.goal_positions: list[np.ndarray] = []
        self.rollouts: dict[int, Rollouts] = {}
        self.cost: dict = {}
        self.board = TensorBoardLog(tensorboard) if tensorboard is not None else None

    def __call__(self, stats: EpochStats) -> None:
        self.rows.append({key: _plain(value) for key, value in stats.row().items()})
        self.positions.append(stats.positions)
        self.goal_positions.append(stats.goal_positions)
        if stats.rollouts is not None:
            self.rollouts[stats.epoch] = stats.rollouts
        if self.board is not None:
            self.board(stats)
        if not self.intermediate:  # Optuna keeps intermediate values, and prunes, in single-objective studies only
            return
        self.trial.report(stats.image_distance, stats.epoch)
        if self.trial.should_prune():
            raise optuna.TrialPruned(f"pruned after epoch {stats.epoch}")

    def series(self) -> dict[str, list]:
        return {key: [row[key] for row in self.rows] for key in (self.rows[0] if self.rows else {})}

    def save(self, artifacts: FileSystemArtifactStore, wall_s: float, cpu_s: float) -> None:
        series = self.series()
        sizes, nbytes = series.get("buffer_size", [0]), series.get("buffer_bytes", [0])
        self.trial.set_user_attr("series", series)
        self.cost = {
            "env_steps": series.get("env_steps", [0])[-1],
            "grad_updates": series.get("grad_updates", [0])[-1],
            "peak_buffer_transitions": max(sizes), "mean_buffer_transitions": float(np.mean(sizes)),
            "peak_buffer_bytes": max(nbytes), "mean_buffer_bytes": float(np.mean(nbytes)),
            "wall_s": wall_s, "cpu_s": cpu_s,
        }
        self.trial.set_user_attr("cost", self.cost)
        if self.board is not None:
            self.board.close()
        if not self.rows:
            return
        with tempfile.TemporaryDirectory() as folder:
            def upload(name: str, contents: bytes) -> str:
                (Path(folder) / name).write_bytes(contents)
                return upload_artifact(artifact_store=artifacts, file_path=str(Path(folder) / name),
                                       study_or_trial=self.trial)

            buffer = io.BytesIO()
            np.savez_compressed(buffer, epoch=np.asarray(series["epoch"]), positions=np.stack(self.positions),
                                goal_positions=np.stack(self.goal_positions))
            self.trial.set_user_attr("trajectories_artifact", upload(TRAJECTORIES, buffer.getvalue()))
            if self.rollouts:  # JSON's keys are strings; harness.records reads them back as epochs
                self.trial.set_user_attr("video_artifacts", {str(epoch): upload(video_name(epoch), r.video)
                                                             for epoch, r in self.rollouts.items()})
                self.trial.set_user_attr("goal_strip_artifacts", {str(epoch): upload(strip_name(epoch), png(r.strip()))
                                                                  for epoch, r in self.rollouts.items()})


def _plain(value):
    """numpy scalars as Python ones, which the storage's JSON accepts."""
    return value.item() if isinstance(value, np.generic) else value
