"""The 48-px beta-VAE of RIG and its -beta-ELBO.

    -beta-ELBO = SSE(x, x_hat) + beta * KL(q(z|x) || N(0, I))

SSE sums the squared error over the 6912 values of an image (-log p(x|z) of a unit Gaussian up to
constants); KL sums over latent dimensions; both average over the batch. This departs from the
reference code's convention (SPEC section 2: MSE averaged over the 6912 values), on measurement: with
the mean, the reconstruction term is ~0.03 against a KL cost of nats, and the posterior collapses
on the navigation envs (KL -> 0.002 at beta = 1, 5 and 20 alike), so z carries nothing for the policy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

IMAGE_SHAPE = (3, 48, 48)
MIN_LOGVAR = math.log(1e-3)


@dataclass(frozen=True)
class ElboTerms:
    neg_elbo: float
    """-beta-ELBO = recon + beta * kl"""
    kl: float
    """KL(q(z|x) || N(0, I)), summed over latent dims, mean over images"""
    recon: float
    """SSE(x, x_hat): squared error summed over an image's values, mean over images"""


def to_tensor(frames: np.ndarray) -> torch.Tensor:
    """uint8 (B, 48, 48, 3) env images -> float32 (B, 3, 48, 48) in [0, 1], the learner's one layout."""
    return torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2).float().div_(255.0)


class ConvVAE(nn.Module):
    def __init__(self, latent_dim: int = 4):
        super().__init__()
        self.latent_dim = latent_dim
        self.encoder = nn.Sequential(
            nn.Conv2d(3, 16, 5, stride=3), nn.ReLU(),  # 48 -> 15
            nn.Conv2d(16, 32, 3, stride=2), nn.ReLU(),  # 15 -> 7
            nn.Conv2d(32, 64, 3, stride=2), nn.ReLU(),  # 7 -> 3
            nn.Flatten(),
            nn.Linear(576, 576),
        )
        self.fc_mu = nn.Linear(576, latent_dim)
        self.fc_logvar = nn.Linear(576, latent_dim)
        self.decoder = nn.Sequential(
            nn.Linear(latent_dim, 576), nn.ReLU(),
            nn.Unflatten(1, (64, 3, 3)),
            nn.ConvTranspose2d(64, 32, 3, stride=2), nn.ReLU(),  # 3 -> 7
            nn.ConvTranspose2d(32, 16, 3, stride=2), nn.ReLU(),  # 7 -> 15
            nn.ConvTranspose2d(16, 3, 6, stride=3),  # 15 -> 48
        )

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu, logvar) of q(z|x); logvar >= log(1e-3) keeps the posterior from collapsing."""
        h = self.encoder(x)
        return self.fc_mu(h), MIN_LOGVAR + self.fc_logvar(h).abs()

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """x_hat clamped to [0, 1]. The clamp passes gradients straight through: with a plain clamp,
        once the white background drives outputs above 1 the object's pixels get no gradient and
        the decoder never learns to draw it."""
        raw = self.decoder(z)
        return raw + (raw.clamp(0.0, 1.0) - raw).detach()

    def forward(self, x: torch.Tensor, sample: bool = True):
        mu, logvar = self.encode(x)
        z = mu + torch.randn_like(mu) * (0.5 * logvar).exp() if sample else mu
        return self.decode(z), mu, logvar

    @torch.no_grad()
    def encode_mean(self, frames: np.ndarray, batch_size: int = 2048) -> np.ndarray:
        """Encoder means z = mu(x) of uint8 HWC frames, as float32 (N, latent_dim)."""
        out = np.empty((len(frames), self.latent_dim), dtype=np.float32)
        for start in range(0, len(frames), batch_size):
            out[start:start + batch_size] = self.encode(to_tensor(frames[start:start + batch_size]))[0].numpy()
        return out


def beta_elbo_loss(x: torch.Tensor, x_hat: torch.Tensor, mu: torch.Tensor, logvar: torch.Tensor,
                   beta: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(loss, recon, kl) with this module's convention (SSE, not the reference's MSE); loss = recon + beta * kl."""
    recon = F.mse_loss(x_hat, x, reduction="sum") / x.shape[0]  # -log p(x|z) + const
    # KL(N(mu, sigma^2) || N(0, I)) = 1/2 sum_j (mu_j^2 + sigma_j^2 - log sigma_j^2 - 1)
    kl = 0.5 * (mu.pow(2) + logvar.exp() - logvar - 1.0).sum(dim=1).mean()
    return recon + beta * kl, recon, kl


class VAETrainer:
    """Adam on the beta-ELBO, and the held-out -beta-ELBO measurement (eval mode, z = mu)."""

    def __init__(self, vae: ConvVAE, beta: float, lr: float):
        self.vae, self.beta = vae, beta
        self.optimizer = torch.optim.Adam(vae.parameters(), lr=lr, fused=True)

    def train_step(self, frames: np.ndarray) -> float:
        self.vae.train()
        x = to_tensor(frames)
        loss, _, _ = beta_elbo_loss(x, *self.vae(x), beta=self.beta)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return loss.item()

    @torch.no_grad()
    def evaluate(self, batches: list[np.ndarray]) -> ElboTerms:
        """The mean over test batches of -beta-ELBO and of its two terms."""
        self.vae.eval()
        totals = np.zeros(3)
        for frames in batches:
            x = to_tensor(frames)
            loss, recon, kl = beta_elbo_loss(x, *self.vae(x, sample=False), beta=self.beta)
            totals += (loss.item(), kl.item(), recon.item())
        neg_elbo, kl, recon = totals / len(batches)
        return ElboTerms(neg_elbo=float(neg_elbo), kl=float(kl), recon=float(recon))
