"""Goal-conditioned SAC in latent space (Haarnoja et al. 2018, with learned temperature).

The state is [z_s, z_g]. Twin Q-networks live in one module whose layers are batched matrix
products over the two members, so both are evaluated in one pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F

from rig import precision
from rig.buffer import Batch

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


class EnsembleLinear(nn.Module):
    """`members` independent linear layers applied as one batched matmul: (E, B, in) -> (E, B, out)."""

    def __init__(self, members: int, in_features: int, out_features: int):
        super().__init__()
        bound = 1.0 / math.sqrt(in_features)  # nn.Linear's default initialisation, per member
        self.weight = nn.Parameter(torch.empty(members, in_features, out_features).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(members, 1, out_features).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class TwinQ(nn.Module):
    """Q_1, Q_2 (s, g, a) -> (2, B)."""

    def __init__(self, in_features: int, hidden_sizes: tuple[int, ...]):
        super().__init__()
        sizes = (in_features, *hidden_sizes)
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += [EnsembleLinear(2, a, b), nn.ReLU(inplace=True)]
        self.hidden = nn.Sequential(*layers)
        self.head = EnsembleLinear(2, sizes[-1], 1)

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x = torch.cat([state, action], dim=1)
        # The output layer in float32 under bfloat16: a Q near -150 would otherwise move in steps of 1.0,
        # coarser than the TD errors that carry learning.
        return precision.float32(self.head, self.hidden(x.expand(2, *x.shape))).squeeze(-1)


class TanhGaussianPolicy(nn.Module):
    def __init__(self, state_dim: int, action_dim: int, hidden_sizes: tuple[int, ...]):
        super().__init__()
        sizes = (state_dim, *hidden_sizes)
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += [nn.Linear(a, b), nn.ReLU(inplace=True)]
        self.hidden = nn.Sequential(*layers)
        self.head = nn.Linear(sizes[-1], 2 * action_dim)

    def _mean_log_std(self, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return precision.float32(self.head, self.hidden(state)).chunk(2, dim=-1)

    def forward(self, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """a ~ tanh(N(mu, sigma)) with its log-probability (change of variables through tanh)."""
        mean, log_std = self._mean_log_std(state)
        std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp()
        u = mean + std * torch.randn_like(mean)
        a = torch.tanh(u)
        # log pi(a) = log N(u; mu, sigma) - sum log(1 - tanh(u)^2), the latter in a stable form
        log_prob = (-0.5 * ((u - mean) / std).pow(2) - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1)
        log_prob = log_prob - (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1)
        return a, log_prob

    def deterministic(self, state: torch.Tensor) -> torch.Tensor:
        """tanh(mean), for evaluation."""
        return torch.tanh(self._mean_log_std(state)[0])


@dataclass(frozen=True)
class SACLosses:
    q: torch.Tensor
    policy: torch.Tensor
    alpha: torch.Tensor


class SAC:
    def __init__(self, latent_dim: int, action_dim: int, hidden_sizes: tuple[int, ...], *, policy_lr: float,
                 q_lr: float, alpha_lr: float, gamma: float, tau: float, bf16: bool = False,
                 device: torch.device | str = "cpu"):
        state_dim = 2 * latent_dim  # [z_s, z_g]
        self.device = torch.device(device)
        # Built on the CPU and then moved, so that a seed gives the same initial weights on every device.
        self.policy = TanhGaussianPolicy(state_dim, action_dim, hidden_sizes).to(self.device)
        self.q = TwinQ(state_dim + action_dim, hidden_sizes).to(self.device)
        self.q_target = TwinQ(state_dim + action_dim, hidden_sizes).to(self.device)
        self.q_target.load_state_dict(self.q.state_dict())
        self.q_target.requires_grad_(False)
        self.log_alpha = torch.zeros(1, device=self.device, requires_grad=True)
        self.target_entropy = -float(action_dim)
        self.gamma, self.tau, self.bf16 = gamma, tau, bool(bf16)
        # One Adam over three groups: one step an update instead of three (each step costs Python overhead).
        self.optimizer = torch.optim.Adam([{"params": self.policy.parameters(), "lr": policy_lr},
                                           {"params": self.q.parameters(), "lr": q_lr},
                                           {"params": [self.log_alpha], "lr": alpha_lr}], fused=True)
        self._q_params = list(self.q.parameters())
        self._q_target_params = list(self.q_target.parameters())

    def state_dict(self) -> dict:
        """Networks, temperature and the optimiser's state."""
        return {"policy": self.policy.state_dict(), "q": self.q.state_dict(), "q_target": self.q_target.state_dict(),
                "log_alpha": self.log_alpha.detach().clone(), "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        """In place, so the parameter lists the optimiser and the Polyak step hold stay valid."""
        for name in ("policy", "q", "q_target"):
            getattr(self, name).load_state_dict(state[name])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.optimizer.load_state_dict(state["optimizer"])

    def _precision(self):
        """bfloat16 matrix products in the hidden layers (output layers, losses, weights, gradients and
        Adam stay float32): several times faster on CPUs with AMX or AVX-512 BF16, and on GPUs."""
        return precision.bfloat16(self.device, self.bf16)

    @torch.no_grad()
    def act(self, z_s: torch.Tensor, z_g: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        state = torch.cat([z_s, z_g], dim=-1)
        with self._precision():
            return self.policy.deterministic(state) if deterministic else self.policy(state)[0]

    def update(self, batch: Batch) -> SACLosses:
        """One gradient step of Q, policy and alpha, then Polyak averaging of the target Qs."""
        with self._precision():
            return self._update(batch)

    def _update(self, batch: Batch) -> SACLosses:
        state = torch.cat([batch.obs, batch.goal], dim=1)
        next_state = torch.cat([batch.next_obs, batch.goal], dim=1)
        alpha = self.log_alpha.exp().detach()

        # Q: y = r + gamma * (1 - done) * (min_k Q'_k(s', a') - alpha * log pi(a'|s')), a' ~ pi(.|s')
        with torch.no_grad():
            next_action, next_log_prob = self.policy(next_state)
            target_v = self.q_target(next_state, next_action).min(dim=0).values - alpha * next_log_prob
            y = batch.reward + self.gamma * (1.0 - batch.done) * target_v
        q_loss = 0.5 * (self.q(state, batch.action) - y).pow(2).mean(dim=1).sum()

        # policy: E[alpha * log pi(a|s) - min_k Q_k(s, a)], a ~ pi(.|s). Q's weights take no gradient from it,
        # only its input does: that also saves a third of the Q backward pass.
        action, log_prob = self.policy(state)
        self.q.requires_grad_(False)
        policy_loss = (alpha * log_prob - self.q(state, action).min(dim=0).values).mean()
        self.q.requires_grad_(True)

        # alpha: drives the policy's entropy towards -|A|
        alpha_loss = -(self.log_alpha * (log_prob.detach() + self.target_entropy)).mean()

        # As in rlkit's SACTrainer (the authors' code), every loss comes from the same parameters before any
        # step. The three reach disjoint parameters, so one backward pass of their sum gives each its own gradient.
        self.optimizer.zero_grad(set_to_none=True)
        (q_loss + policy_loss + alpha_loss).backward()
        self.optimizer.step()

        with torch.no_grad():
            torch._foreach_lerp_(self._q_target_params, self._q_params, self.tau)
        return SACLosses(q=q_loss.detach(), policy=policy_loss.detach(), alpha=alpha_loss.detach())
