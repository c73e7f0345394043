"""What a run shows of its evaluation episodes: the frames a video epoch records (`Rollouts`), as an animated WebP
(observation, goal image and VAE reconstruction side by side, the episodes one after another) and as a goal strip,
a PNG of each episode's final observation above its goal image.

Pillow encodes both (it comes with matplotlib). WebP, not GIF: a GIF of one 50-step episode at 48 px is ~120 KB
(the reconstruction's shades defeat its 256-colour LZW), a WebP 6-30 KB, and a study leaves one per trial in
the committed results; optuna-dashboard and TensorBoard show either in an image tag, and MP4 neither. Frames keep
their 48 px: the viewers scale them.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from PIL import Image

FPS = 10
"""frames per second of a video: a 50-step episode plays in 5 s"""
FRAME_MS = 1000 // FPS
QUALITY = 70
"""WebP's lossy quality, for the frames it encodes lossy: the point and the arm stay sharp at 48 px"""
GAP = 2
"""pixels between the panels of a frame and between a strip's images"""
GAP_GREY = 128
"""their shade: apart from the navigation envs' white and the robot's table alike"""
VIDEO_SUFFIX, STRIP_SUFFIX = ".webp", ".png"


def video_name(epoch: int) -> str:
    """The file name of epoch `epoch`'s video, in a run folder and as a trial's artifact."""
    return f"video-epoch-{epoch}{VIDEO_SUFFIX}"


def strip_name(epoch: int) -> str:
    """The file name of epoch `epoch`'s goal strip, in a run folder and as a trial's artifact."""
    return f"goals-epoch-{epoch}{STRIP_SUFFIX}"


@dataclass(frozen=True)
class Rollouts:
    """The evaluation episodes of a video epoch (TrainConfig.video_epochs), as the trainer saw them."""

    frames: np.ndarray
    """(video episodes, l + 1, 3, 48, 48, 3) uint8: at every step of the first episodes, the observation, the goal
    image and the VAE's reconstruction of the observation (an episode the env ended early repeats its last step)"""
    finals: np.ndarray
    """(eval episodes, 2, 48, 48, 3) uint8: every episode's final observation and its goal image"""

    @property
    def frame_shape(self) -> tuple[int, int, int]:
        """(height, width, 3) of a video's frame"""
        return _side_by_side(self.frames[0, 0]).shape

    @cached_property
    def video(self) -> bytes:
        """The frames as an animated WebP, looping, the episodes one after another: encoded once for the run
        folder, TensorBoard and the trial's artifacts."""
        frames = [Image.fromarray(_side_by_side(step)) for episode in self.frames for step in episode]
        out = io.BytesIO()
        frames[0].save(out, format="WEBP", save_all=True, append_images=frames[1:], duration=FRAME_MS, loop=0,
                       quality=QUALITY, method=6, allow_mixed=True)
        return out.getvalue()

    def strip(self) -> np.ndarray:
        """The goal strip: each episode a column, its final observation above its goal image."""
        return _side_by_side(np.stack([_above(*pair) for pair in self.finals]))


def _side_by_side(images: np.ndarray) -> np.ndarray:
    """(n, h, w, 3) images in a row, GAP pixels apart."""
    gap = np.full((images.shape[1], GAP, 3), GAP_GREY, np.uint8)
    return np.concatenate([part for image in images for part in (gap, image)][1:], axis=1)


def _above(top: np.ndarray, bottom: np.ndarray) -> np.ndarray:
    return np.concatenate([top, np.full((GAP, *top.shape[1:]), GAP_GREY, np.uint8), bottom])


def strip_images(strip: np.ndarray, side: int) -> tuple[np.ndarray, np.ndarray]:
    """A goal strip's (episodes, side, side, 3) final observations and goal images, as `Rollouts.strip` laid them."""
    columns = range(0, strip.shape[1] + GAP, side + GAP)
    finals = np.stack([strip[:side, x:x + side] for x in columns])
    goals = np.stack([strip[side + GAP:, x:x + side] for x in columns])
    return finals, goals


def png(image: np.ndarray) -> bytes:
    out = io.BytesIO()
    Image.fromarray(image).save(out, format="PNG", optimize=True)
    return out.getvalue()


def read_image(data: bytes) -> np.ndarray:
    """A PNG's (or a video's first frame's) RGB pixels."""
    with Image.open(io.BytesIO(data)) as image:
        return np.asarray(image.convert("RGB"))


def frame_count(data: bytes) -> int:
    """The frames a video plays at FPS: WebP's encoder stores a run of identical frames (a point at rest) as one
    frame that lasts as long as they do."""
    with Image.open(io.BytesIO(data)) as image:
        duration = 0
        for index in range(getattr(image, "n_frames", 1)):
            image.seek(index)
            image.load()  # which reads the frame's duration
            duration += image.info["duration"]
    return round(duration / FRAME_MS)
