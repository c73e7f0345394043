"""A run's TensorBoard event files: a trainer callback that writes each epoch's scalars (TAGS, at step = epoch) and,
at a video epoch, its rollout video and goal strip (rig.video) into one folder. `tensorboard --logdir` over run
folders, or over a study's trial folders, shows each run by its folder's name.

On for every run: an epoch's scalars cost microseconds and its events a few KB, where a run's epochs take seconds
to minutes; the events are flushed after every epoch, so a run that stops keeps the epochs it finished.
"""

from __future__ import annotations

from pathlib import Path

from tensorboard.compat.proto.summary_pb2 import Summary
from torch.utils.tensorboard import SummaryWriter

from rig.trainer import EpochStats

EVENTS = "events.out.tfevents.*"
"""the event files' names, as TensorBoard writes them"""
VIDEO_TAG, STRIP_TAG = "rollout/video", "rollout/goal_strip"

TAGS: dict[str, str] = {
    "image_distance": "eval/image_distance", "latent_distance": "eval/latent_distance",
    "goal_distance": "eval/goal_distance", "hand_distance": "eval/hand_distance",
    "puck_distance": "eval/puck_distance", "success": "eval/success",
    "neg_elbo": "vae/L", "kl": "vae/kl", "sse": "vae/sse", "recon": "vae/recon",
    "neg_elbo_reference": "vae/L_reference_units", "neg_elbo_per_image": "vae/L_per_image_units",
    "n_e": "counts/N_e", "n_b": "counts/N_b", "n_theta": "counts/N_theta",
    "q_loss": "sac/q_loss", "policy_loss": "sac/policy_loss", "alpha": "sac/alpha",
    "buffer_size": "buffer/transitions", "buffer_bytes": "buffer/bytes",
    "env_steps": "totals/env_steps", "grad_updates": "totals/grad_updates",
    "explore_s": "wall_s/explore", "update_s": "wall_s/update", "eval_s": "wall_s/eval", "vae_s": "wall_s/vae",
    "wall_s": "wall_s/epoch",
    "explore_cpu_s": "cpu_s/explore", "update_cpu_s": "cpu_s/update", "eval_cpu_s": "cpu_s/eval",
    "vae_cpu_s": "cpu_s/vae", "cpu_s": "cpu_s/epoch",
}
"""EpochStats field -> its scalar's tag: every number of an epoch but the epoch itself (the step)"""


class TensorBoardLog:
    """Writes the event files of one run into `folder`, replacing any there (a resumed run's writer is handed its
    earlier epochs again, as rig.run_dir's is)."""

    def __init__(self, folder: Path):
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for old in folder.glob(EVENTS):
            old.unlink()
        self.writer = SummaryWriter(str(folder))

    def __call__(self, stats: EpochStats) -> None:
        for name, tag in TAGS.items():
            self.writer.add_scalar(tag, getattr(stats, name), stats.epoch)
        if stats.rollouts is not None:
            self.writer.add_image(STRIP_TAG, stats.rollouts.strip(), stats.epoch, dataformats="HWC")
            # An animated image, as SummaryWriter.add_video writes one (its GIF needs moviepy): the image plugin
            # shows the encoded bytes as they are.
            height, width, _ = stats.rollouts.frame_shape
            video = Summary.Image(height=height, width=width, colorspace=3, encoded_image_string=stats.rollouts.video)
            self.writer.file_writer.add_summary(Summary(value=[Summary.Value(tag=VIDEO_TAG, image=video)]),
                                                stats.epoch)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()
