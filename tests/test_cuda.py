"""The trainer's parts on CUDA: the same maths as on the CPU, where the data lives. Skipped without CUDA."""

import numpy as np
import pytest
import torch

from rig import device as rig_device
from rig.buffer import LatentReplayBuffer
from rig.config import make_config
from rig.sac import SAC
from rig.trainer import train
from rig.vae import ConvVAE, VAETrainer

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device (torch sees none)")
CUDA = torch.device("cuda:0")


def filled(device, frames_device=None, seed=0):
    """The same trajectories in a buffer on `device`, sampled from the same seed."""
    data = np.random.default_rng(1)
    buffer = LatentReplayBuffer(500, (48, 48, 3), 2, 4, np.random.default_rng(seed), device, frames_device)
    for _ in range(12):
        buffer.add_trajectory(data.integers(0, 256, (51, 48, 48, 3), dtype=np.uint8),
                              data.standard_normal((51, 4), dtype=np.float32),
                              data.uniform(-1, 1, (50, 2)).astype(np.float32), data.standard_normal(4, dtype=np.float32),
                              terminated=bool(data.integers(2)))
    return buffer


def test_a_cuda_batch_is_the_cpu_batch_on_the_device():
    cpu, cuda = filled("cpu"), filled(CUDA)
    assert len(cuda) == len(cpu) == 500  # trimmed alike
    for _ in range(3):
        a, b = cpu.sample(256, 0.2, 0.5, reward_scale=2.0), cuda.sample(256, 0.2, 0.5, reward_scale=2.0)
        for name in ("obs", "goal", "action", "next_obs", "done"):
            assert getattr(b, name).device == CUDA
            torch.testing.assert_close(getattr(b, name).cpu(), getattr(a, name), rtol=0, atol=0)
        torch.testing.assert_close(b.reward.cpu(), a.reward)
    frames = cuda.sample_frames(64, half=1)
    assert frames.device == CUDA and frames.dtype == torch.uint8
    assert torch.equal(frames.cpu(), cpu.sample_frames(64, half=1))


def test_frames_in_host_memory_serve_the_vae_on_the_device():
    buffer = filled(CUDA, frames_device="cpu")
    assert buffer.frames.view().device.type == "cpu" and buffer.latents.view().device == CUDA
    vae = ConvVAE(4).to(CUDA)
    trainer = VAETrainer(vae, beta=20.0, lr=1e-3)
    assert np.isfinite(trainer.train_step(buffer.sample_frames(32, half=0)))
    buffer.refresh_latents(vae.encode_mean)
    expected = vae.encode_mean(buffer.frames.view().numpy())  # the host path: numpy in, numpy out
    torch.testing.assert_close(buffer.latents.view().cpu(), torch.from_numpy(expected), rtol=1e-4, atol=1e-5)


def test_sac_updates_on_the_device_in_both_precisions():
    buffer = filled(CUDA)
    for bf16 in (False, True):
        sac = SAC(4, 2, (64, 64), policy_lr=1e-3, q_lr=1e-3, alpha_lr=1e-3, gamma=0.99, tau=0.005, bf16=bf16,
                  device=CUDA)
        losses = [sac.update(buffer.sample(128, 0.2, 0.5)) for _ in range(20)]
        assert all(torch.isfinite(torch.stack([l.q, l.policy, l.alpha])).all() for l in losses)
        assert losses[0].q.device == CUDA


def test_smoke_run_on_cuda_with_frames_on_the_device_and_on_the_host(monkeypatch):
    for share in (rig_device.FRAME_SHARE, 0.0):  # 0: the frames never fit, so they stay on the host
        monkeypatch.setattr(rig_device, "FRAME_SHARE", share)
        config = make_config("smoke", epochs=2, device="cuda:0")
        epochs = train(config).epochs
        assert len(epochs) == 2 and all(np.isfinite(e.neg_elbo) and np.isfinite(e.q_loss) for e in epochs)
    assert rig_device.describe(config).startswith("device: cuda:0 (")
