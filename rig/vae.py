"""The 48-px beta-VAE of RIG and its -beta-ELBO in the reference code's units.

    L = -beta-ELBO = w * SSE(x, x_hat) + beta * KL(q(z|x) || N(0, I))

SSE sums the squared error over the 6912 values of an image (-log p(x|z) of a unit Gaussian up to
constants) and KL over the latent dimensions; both are means over the images of a batch. w is the
convention's weight of the reconstruction term (SPEC section 2):
- `reference` (the default): rlkit's loss on PyTorch 1.0-1.6, where `F.mse_loss(x, x_hat,
  reduction='elementwise_mean')` summed the squared error over the whole batch while the KL stayed a
  batch mean. So w is that batch's size, fixed by the convention (64 in pretraining, 128 online and in
  the test pass), not the profile's batch size: a smaller batch changes cost, never L's units.
  L is then ~10^3 and xi in [0.1, 2] spans the rule's clip range, as in the paper.
- `per-image` (this project's earlier convention): w = 1 in every phase. L is ~60-250, so at the
  paper's bounds most of the xi range clips N_e to its floor; it needed beta = 5 to keep nowall's
  posterior open.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from rig import precision
from rig.conventions import CONVENTIONS, IMAGE_SHAPE

MIN_LOGVAR = math.log(1e-3)


@dataclass(frozen=True)
class ElboTerms:
    neg_elbo: float
    """L = recon + beta * kl, in the convention's units (test weight)"""
    kl: float
    """KL(q(z|x) || N(0, I)) in nats, summed over latent dims, mean over images"""
    recon: float
    """w * SSE: the convention's reconstruction term"""
    sse: float
    """SSE(x, x_hat): squared error summed over an image's values, mean over images (any convention)"""
    beta: float
    """the KL weight these terms were measured with"""

    def neg_elbo_in(self, convention: str) -> float:
        """L as `convention` would measure it from the same two terms."""
        return CONVENTIONS[convention].test_weight * self.sse + self.beta * self.kl


def to_tensor(frames: np.ndarray | torch.Tensor, device: torch.device | str = "cpu") -> torch.Tensor:
    """uint8 (B, 48, 48, 3) env images -> float32 (B, 3, 48, 48) in [0, 1] on `device`, the learner's one
    layout: channels-last in memory, as the frames come, with no copy but the conversion. They travel as uint8,
    a quarter of the bytes."""
    frames = torch.from_numpy(np.ascontiguousarray(frames)) if isinstance(frames, np.ndarray) else frames
    return frames.to(device).permute(0, 3, 1, 2).float().div_(255.0)


def to_subpixel_tensor(frames: np.ndarray | torch.Tensor, scale: int,
                       device: torch.device | str = "cpu") -> torch.Tensor:
    """The same images as `to_tensor` in the sub-pixel decoder's layout (TensorFlow's space_to_depth):
    (B, scale^2 * 3, 48 / scale, 48 / scale), channel (r_h * scale + r_w) * 3 + c holding pixel
    (scale * p + r_h, scale * q + r_w) of colour c. Channels-last in memory, as the decoder's output is, so
    that their difference takes one pass; a pixel's colours stay side by side, so the copy moves whole runs."""
    frames = torch.from_numpy(np.ascontiguousarray(frames)) if isinstance(frames, np.ndarray) else frames
    b, h, w, c = frames.shape
    rows = frames.reshape(b, h // scale, scale, w // scale, scale * c).transpose(2, 3)  # (b, p, q, r_h, r_w c)
    return rows.reshape(b, h // scale, w // scale, -1).to(device).permute(0, 3, 1, 2).float().div_(255.0)


def depth_to_space(x: torch.Tensor, scale: int) -> torch.Tensor:
    """The inverse of `to_subpixel_tensor`'s layout: (B, scale^2 * C, P, Q) -> (B, C, scale * P, scale * Q)."""
    b, _, p, q = x.shape
    blocks = x.permute(0, 2, 3, 1).reshape(b, p, q, scale, scale, -1)  # (b, p, q, r_h, r_w, c)
    return blocks.permute(0, 5, 1, 3, 2, 4).reshape(b, -1, p * scale, q * scale)


def subpixel_kernel(deconv: nn.ConvTranspose2d) -> tuple[torch.Tensor, torch.Tensor]:
    """The weight and bias of the convolution that computes `deconv` (kernel k = m * s, stride s, no padding)
    as s^2 interleaved images in `to_subpixel_tensor`'s layout (a sub-pixel convolution, Shi et al. 2016).
    Output row s * p + r of the transposed convolution is sum_a x[p - a] W[s * a + r] over a in [0, m): a
    cross-correlation over the input padded by m - 1, with the kernel's taps a reversed."""
    c_in, c_out, k, _ = deconv.weight.shape
    s = deconv.stride[0]
    m = k // s
    w = deconv.weight.reshape(c_in, c_out, m, s, m, s).flip(2, 4)  # (in, out, a_h, r_h, a_w, r_w)
    return w.permute(3, 5, 1, 0, 2, 4).reshape(s * s * c_out, c_in, m, m), deconv.bias.repeat(s * s)


class _ClampStraightThrough(torch.autograd.Function):
    """clamp(x, 0, 1) whose gradient passes straight through. With a plain clamp, once the white background
    drives outputs above 1 the object's pixels get no gradient and the decoder never learns to draw it."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        return x.clamp(0.0, 1.0)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        return grad


class _ClampedSquaredError(torch.autograd.Function):
    """sum (clamp(raw, 0, 1) - x)^2 with the clamp's gradient passed straight through: d/d raw = 2 (x_hat - x).
    In three passes over the images and one back, each in raw's layout (mse_loss's backward zero-fills a
    gradient in another layout, which the convolution's backward then copies)."""

    @staticmethod
    def forward(ctx, raw: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        error = raw.clamp(0.0, 1.0).sub_(x)
        ctx.save_for_backward(error)
        return error.square().sum()

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor, None]:
        (error,) = ctx.saved_tensors
        return error * (2.0 * grad), None


class ConvVAE(nn.Module):
    """`bf16`: the convolutions and the hidden linear layers in bfloat16 (rig.precision); the heads of
    q(z|x), the decoder's output, L and every weight stay float32. L moves by well under 1% (tests).

    `fast` (the default) computes the same network and L in a faster way on CPUs: tensors channels-last, and
    the decoder's last layer as a sub-pixel convolution whose output L's squared error is taken in, as the sum
    over pixels does not depend on their order (oneDNN's transposed convolution for 16 -> 3 channels at stride
    3 took as long as the rest of a training step). False: the earlier path, for `make bench`'s side-by-side
    and the test that both give the same L and gradients."""

    def __init__(self, latent_dim: int = 4, bf16: bool = False, fast: bool = True):
        super().__init__()
        self.latent_dim, self.bf16, self.fast = latent_dim, bool(bf16), bool(fast)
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
        if self.fast:
            self.to(memory_format=torch.channels_last)

    @property
    def upscale(self) -> int:
        """the stride of the decoder's last layer: its sub-pixel output has upscale^2 images of a 1/upscale side"""
        return self.decoder[-1].stride[0]

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu, logvar) of q(z|x); logvar >= log(1e-3) keeps the posterior from collapsing."""
        with precision.bfloat16(x.device, self.bf16):
            h = self.encoder(x)
            return precision.float32(self.fc_mu, h), MIN_LOGVAR + precision.float32(self.fc_logvar, h).abs()

    @staticmethod
    def latent(mu: torch.Tensor, logvar: torch.Tensor, sample: bool) -> torch.Tensor:
        """z = mu + sigma * eps, eps ~ N(0, I) (the reparameterisation), or z = mu"""
        return mu + torch.randn_like(mu) * (0.5 * logvar).exp() if sample else mu

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """x_hat, clamped to [0, 1] with a straight-through gradient."""
        if self.fast:
            return depth_to_space(self.decode_subpixel(z), self.upscale)
        with precision.bfloat16(z.device, self.bf16):
            raw = self.decoder(z).float()
        return raw + (raw.clamp(0.0, 1.0) - raw).detach()

    def decode_subpixel(self, z: torch.Tensor) -> torch.Tensor:
        """x_hat in `to_subpixel_tensor`'s layout, clamped to [0, 1] with a straight-through gradient."""
        return _ClampStraightThrough.apply(self._decode_subpixel_raw(z))

    def _decode_subpixel_raw(self, z: torch.Tensor) -> torch.Tensor:
        with precision.bfloat16(z.device, self.bf16):
            h = self.decoder[:-1](z)
            weight, bias = subpixel_kernel(self.decoder[-1])
            return F.conv2d(h, weight, bias, padding=weight.shape[-1] - 1).float()

    def forward(self, x: torch.Tensor, sample: bool = True):
        mu, logvar = self.encode(x)
        return self.decode(self.latent(mu, logvar, sample)), mu, logvar

    def sse_and_kl(self, frames: np.ndarray | torch.Tensor, sample: bool) -> tuple[torch.Tensor, torch.Tensor]:
        """`elbo_terms` of uint8 frames, z sampled from q(z|x) or z = mu."""
        x = to_tensor(frames, self.device)
        mu, logvar = self.encode(x)
        z = self.latent(mu, logvar, sample)
        if not self.fast:
            return elbo_terms(x, self.decode(z), mu, logvar)
        target = to_subpixel_tensor(frames, self.upscale, self.device)
        sse = _ClampedSquaredError.apply(self._decode_subpixel_raw(z), target) / len(target)
        return sse, kl_divergence(mu, logvar)

    @property
    def device(self) -> torch.device:
        return self.fc_mu.weight.device

    @torch.inference_mode()
    def encode_mean(self, frames: np.ndarray | torch.Tensor, batch_size: int = 512) -> np.ndarray | torch.Tensor:
        """Encoder means z = mu(x) of uint8 HWC frames, float32 (N, latent_dim): a numpy array for a numpy
        array, a tensor on the VAE's device for a tensor (on any device). A batch's activations stay under
        glibc's largest mmap threshold (rig.memory), so they reuse freed memory."""
        out = torch.empty((len(frames), self.latent_dim), device=self.device)
        for start in range(0, len(frames), batch_size):
            out[start:start + batch_size] = self.encode(to_tensor(frames[start:start + batch_size], self.device))[0]
        return out.cpu().numpy() if isinstance(frames, np.ndarray) else out

    @torch.inference_mode()
    def reconstruct(self, frames: np.ndarray) -> np.ndarray:
        """decode(mu(x)) of uint8 HWC frames, as uint8 HWC frames: what the VAE makes of what it sees."""
        x_hat = self.decode(self.encode(to_tensor(frames, self.device))[0])
        return x_hat.mul(255.0).round().to(torch.uint8).permute(0, 2, 3, 1).cpu().numpy()


def elbo_terms(x: torch.Tensor, x_hat: torch.Tensor, mu: torch.Tensor,
               logvar: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(SSE, KL), each a mean over the batch's images."""
    sse = F.mse_loss(x_hat, x, reduction="sum") / len(x)  # -log p(x|z) of a unit Gaussian, up to constants
    return sse, kl_divergence(mu, logvar)


def kl_divergence(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, sigma^2) || N(0, I)) = 1/2 sum_j (mu_j^2 + sigma_j^2 - log sigma_j^2 - 1), mean over the batch."""
    return 0.5 * (mu.pow(2) + logvar.exp() - logvar - 1.0).sum(dim=1).mean()


class VAETrainer:
    """Adam on L = w * SSE + beta * KL, and the held-out L (eval mode, z = mu)."""

    def __init__(self, vae: ConvVAE, beta: float, lr: float, convention: str = "reference"):
        self.vae, self.beta, self.convention = vae, beta, CONVENTIONS[convention]
        self.optimizer = torch.optim.Adam(vae.parameters(), lr=lr, fused=True)

    def state_dict(self) -> dict:
        return {"vae": self.vae.state_dict(), "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.vae.load_state_dict(state["vae"])
        self.optimizer.load_state_dict(state["optimizer"])

    def train_step(self, frames: np.ndarray | torch.Tensor, pretraining: bool = False) -> float:
        """One Adam step on a batch; returns its L (with the pretraining or the online weight)."""
        self.vae.train()
        sse, kl = self.vae.sse_and_kl(frames, sample=True)
        w = self.convention.pretrain_weight if pretraining else self.convention.online_weight
        loss = w * sse + self.beta * kl
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return loss.item()

    @torch.inference_mode()
    def evaluate(self, batches: list[np.ndarray | torch.Tensor]) -> ElboTerms:
        """The means over test batches of L and of its terms."""
        self.vae.eval()
        totals = np.zeros(2)
        for frames in batches:
            totals += [term.item() for term in self.vae.sse_and_kl(frames, sample=False)]
        sse, kl = (float(v) for v in totals / len(batches))
        recon = self.convention.test_weight * sse
        return ElboTerms(neg_elbo=recon + self.beta * kl, kl=kl, recon=recon, sse=sse, beta=self.beta)
