"""What the VAE's stored numbers mean, apart from the VAE (and torch), so that what reads them (the reports) need
not load it: the image shape, the image distance and the conventions of L's reconstruction weight (rig.vae's
docstring)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

IMAGE_SHAPE = (3, 48, 48)


def image_distance(image: np.ndarray, goal_image: np.ndarray) -> float:
    """||x - x_g||_2 over the 6912 values of two uint8 images, each value scaled to [0, 1]: the paper's measure."""
    return float(np.linalg.norm((image.astype(np.float32) - goal_image.astype(np.float32)) / 255.0))


@dataclass(frozen=True)
class ElboConvention:
    """The weight w of the reconstruction term in L = w * SSE + beta * KL, per phase."""

    name: str
    """`reference` or `per-image`"""
    pretrain_weight: float
    """w while pretraining on goal images (the reference's pretraining batch, 64)"""
    online_weight: float
    """w while fine-tuning on the buffer each epoch (the reference's online batch, 128)"""
    test_weight: float
    """w of the measured L that drives the rule (the reference's test batch, 128)"""


CONVENTIONS = {
    "reference": ElboConvention("reference", pretrain_weight=64, online_weight=128, test_weight=128),
    "per-image": ElboConvention("per-image", pretrain_weight=1, online_weight=1, test_weight=1),
}
