"""The latent replay buffer: whole trajectories, frames stored once as uint8, goal relabelling.

A trajectory of T transitions stores its T + 1 frames back to back; transition t of it uses frames
t (s) and t + 1 (s'). Capacity counts transitions and may change at run time: the oldest whole
trajectories are dropped until the rest fit (the paper cuts trajectories, not transitions), the
newest is always kept. Latents z = mu(x) are stored beside the frames and refreshed after every
VAE update, so rewards r = -||z(s') - z_g|| are recomputed from current latents at each sample.
"""

from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch


class _Fifo:
    """Rows appended at the back, dropped from the front, addressed by ever-growing absolute indices.

    Storage is one tensor on one device; when the back runs out of room the live rows move to a fresh
    tensor with half again as much room, so memory follows the live size (shrinks too) at O(1)
    amortised cost.
    """

    def __init__(self, row_shape: tuple[int, ...], dtype: torch.dtype, device: torch.device):
        self._data = torch.empty((0, *row_shape), dtype=dtype, device=device)
        self._start = 0  # position of the first live row in the tensor
        self._end = 0
        self.base = 0  # absolute index of the first live row

    def __len__(self) -> int:
        return self._end - self._start

    @property
    def nbytes(self) -> int:
        """Bytes the live rows hold (not the room allocated for more)."""
        return len(self) * math.prod(self._data.shape[1:]) * self._data.element_size()

    def append(self, rows: np.ndarray | torch.Tensor) -> int:
        """Appends rows (copied onto the storage's device); returns the absolute index of the first one."""
        if self._end + len(rows) > len(self._data):
            live = len(self)
            data = self._data.new_empty((live + len(rows) + (live + len(rows)) // 2, *self._data.shape[1:]))
            data[:live] = self._data[self._start:self._end]
            self._data, self._start, self._end = data, 0, live
        first = self.base + len(self)
        self._data[self._end:self._end + len(rows)] = torch.as_tensor(rows).to(self._data.device)
        self._end += len(rows)
        return first

    def drop_front(self, n: int) -> None:
        self._start += n
        self.base += n

    def view(self) -> torch.Tensor:
        """The live rows; position p holds absolute index base + p."""
        return self._data[self._start:self._end]

    def state_dict(self) -> dict:
        return {"rows": self.view().clone(), "base": self.base}

    def load_state_dict(self, state: dict) -> None:
        if state["rows"].shape[1:] != self._data.shape[1:]:
            raise ValueError(f"stored rows of shape {tuple(state['rows'].shape[1:])}, not {tuple(self._data.shape[1:])}")
        self._data = state["rows"].to(self._data.device, self._data.dtype).clone()
        self._start, self._end, self.base = 0, len(self._data), int(state["base"])


@dataclass(frozen=True)
class Batch:
    """A relabelled SAC batch in latent space."""
    obs: torch.Tensor
    """z_s (B, d)"""
    goal: torch.Tensor
    """relabelled z_g (B, d)"""
    action: torch.Tensor
    """a (B, |A|)"""
    reward: torch.Tensor
    """r = -||z(s') - z_g||_2 (B,)"""
    next_obs: torch.Tensor
    """z_s' (B, d)"""
    done: torch.Tensor
    """1.0 where s' is terminal (the env ended the episode there), else 0.0 (B,)"""


class LatentReplayBuffer:
    """On `device`: latents, actions, goals, terminal flags and so every gather and reward of a batch.
    On the host: the integer bookkeeping (frame and episode indices) and the random draws of a batch,
    from `rng`, whose few indices are then copied to the device. Frames on `frames_device` (default
    `device`): the host when the device has no room for them."""

    def __init__(self, capacity: int, frame_shape: tuple[int, ...], action_dim: int, latent_dim: int,
                 rng: np.random.Generator, device: torch.device | str = "cpu",
                 frames_device: torch.device | str | None = None):
        self.capacity = capacity
        self.latent_dim = latent_dim
        self.rng = rng
        self.device = torch.device(device)
        host = torch.device("cpu")
        self.frames = _Fifo(frame_shape, torch.uint8, torch.device(frames_device or device))
        self.latents = _Fifo((latent_dim,), torch.float32, self.device)
        # Per transition: its action, rollout goal, whether s' is terminal, the absolute index of its
        # s' frame and of the last transition of its trajectory (the range of the future strategy).
        self.actions = _Fifo((action_dim,), torch.float32, self.device)
        self.goals = _Fifo((latent_dim,), torch.float32, self.device)
        self.terminal = _Fifo((), torch.float32, self.device)
        self.next_frame = _Fifo((), torch.int64, host)
        self.episode_last = _Fifo((), torch.int64, host)
        self._per_transition = (self.actions, self.goals, self.terminal, self.next_frame, self.episode_last)
        self._trajectories: deque[tuple[int, int]] = deque()  # (frames, transitions), oldest first

    def __len__(self) -> int:
        """Stored transitions."""
        return len(self.actions)

    @property
    def nbytes(self) -> int:
        """Bytes held by the stored transitions."""
        return sum(p.nbytes for p in (self.frames, self.latents, *self._per_transition))

    def add_trajectory(self, frames: np.ndarray, latents: np.ndarray | torch.Tensor, actions: np.ndarray,
                       goal: np.ndarray, terminated: bool = False) -> None:
        """frames/latents (T + 1, ...) of s_0..s_T, actions (T, |A|), the rollout goal z_g (d,);
        `terminated`: the env ended the episode at s_T (not a time limit or a cut)."""
        steps = len(actions)
        if steps < 1 or len(frames) != steps + 1 or len(latents) != steps + 1:
            raise ValueError(f"a trajectory needs T >= 1 actions and T + 1 frames, got {steps} and {len(frames)}")
        first_frame = self.frames.append(frames)
        self.latents.append(latents)
        first = self.actions.append(actions)
        self.goals.append(torch.as_tensor(goal).expand(steps, self.latent_dim))
        self.terminal.append((np.arange(steps) == steps - 1) * np.float32(terminated))
        self.next_frame.append(first_frame + 1 + np.arange(steps))
        self.episode_last.append(np.full(steps, first + steps - 1))
        self._trajectories.append((steps + 1, steps))
        self._trim()

    def state_dict(self) -> dict:
        """Capacity, stored rows, bookkeeping and the draw stream's state: tensors and plain values only."""
        return {"capacity": self.capacity, "rng": json.dumps(self.rng.bit_generator.state),
                "trajectories": torch.tensor(list(self._trajectories), dtype=torch.int64).reshape(-1, 2),
                **{name: fifo.state_dict() for name, fifo in self._fifos().items()}}

    def load_state_dict(self, state: dict) -> None:
        """The buffer as `state_dict` saw it; its shapes must match this buffer's."""
        self.capacity = int(state["capacity"])
        self.rng.bit_generator.state = json.loads(state["rng"])
        self._trajectories = deque((int(f), int(s)) for f, s in state["trajectories"].tolist())
        for name, fifo in self._fifos().items():
            fifo.load_state_dict(state[name])

    def _fifos(self) -> dict[str, _Fifo]:
        return {"frames": self.frames, "latents": self.latents, "actions": self.actions, "goals": self.goals,
                "terminal": self.terminal, "next_frame": self.next_frame, "episode_last": self.episode_last}

    def set_capacity(self, capacity: int) -> None:
        """N_b: growing drops nothing; shrinking drops the oldest whole trajectories."""
        self.capacity = capacity
        self._trim()

    def _trim(self) -> None:
        while len(self._trajectories) > 1 and len(self) > self.capacity:
            n_frames, n_steps = self._trajectories.popleft()
            for fifo in (self.frames, self.latents):
                fifo.drop_front(n_frames)
            for fifo in self._per_transition:
                fifo.drop_front(n_steps)

    def refresh_latents(self, encode: Callable[[torch.Tensor], np.ndarray | torch.Tensor]) -> None:
        """Re-encodes every stored frame with the current encoder (after each VAE update)."""
        self.latents.view().copy_(torch.as_tensor(encode(self.frames.view())))

    def _on(self, device: torch.device, indices: np.ndarray) -> torch.Tensor:
        """Host indices on `device`; to CUDA through pinned memory, so the copy does not wait for the GPU."""
        tensor = torch.from_numpy(indices)
        return tensor.pin_memory().to(device, non_blocking=True) if device.type == "cuda" else tensor

    def sample_frames(self, batch_size: int, half: int) -> torch.Tensor:
        """Uniform next-observation frames s' of the transitions in one half, by the parity of their
        absolute index (0: VAE train, 1: held-out test). An index's parity never changes, so an image
        stays in its half after trims."""
        first = (half - self.actions.base) % 2  # position of the half's first transition
        count = (len(self) - first + 1) // 2
        if count < 1:
            raise ValueError("the buffer holds no transition of that half yet")
        t = first + 2 * self.rng.integers(count, size=batch_size)
        positions = self.next_frame.view().numpy()[t] - self.frames.base
        return self.frames.view()[self._on(self.frames.view().device, positions)]

    def sample(self, batch_size: int, rollout_fraction: float, prior_fraction: float, reward_scale: float = 1.0) -> Batch:
        """Uniform transitions, relabelled: a fraction keeps its rollout goal, a fraction gets
        z ~ N(0, I), the rest the s' latent of a uniform step j in [t, end of its trajectory]."""
        # The draws, on the host: transitions t, prior goals, future steps j.
        t = self.rng.integers(len(self), size=batch_size)
        n_rollout, n_prior = int(batch_size * rollout_fraction), int(batch_size * prior_fraction)
        prior_goal = self.rng.standard_normal((n_prior, self.latent_dim), dtype=np.float32)
        future = np.arange(n_rollout + n_prior, batch_size)
        last = self.episode_last.view().numpy()[t[future]] - self.actions.base
        j = self.rng.integers(t[future], last + 1)  # inclusive of the step itself and the last one
        next_frame = self.next_frame.view().numpy() - self.frames.base
        # One copy of the indices to the device: t, the s' frame of t, the s' frame of j.
        t, next_pos, future_pos = self._on(self.device, np.concatenate([t, next_frame[t], next_frame[j]])).split(
            (batch_size, batch_size, len(j)))

        latents = self.latents.view()
        obs, next_obs = latents[next_pos - 1], latents[next_pos]
        goal = self.goals.view()[t]
        goal[n_rollout:n_rollout + n_prior] = self._on(self.device, prior_goal)
        goal[n_rollout + n_prior:] = latents[future_pos]
        reward = -reward_scale * torch.linalg.vector_norm(next_obs - goal, dim=1)
        return Batch(obs=obs, goal=goal, action=self.actions.view()[t], reward=reward, next_obs=next_obs,
                     done=self.terminal.view()[t])
