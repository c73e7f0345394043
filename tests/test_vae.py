import math

import numpy as np
import torch

from rig.vae import ConvVAE, VAETrainer, beta_elbo_loss, to_tensor


def test_shapes_and_range():
    vae = ConvVAE(latent_dim=4)
    x = to_tensor(np.random.default_rng(0).integers(0, 256, (5, 48, 48, 3), dtype=np.uint8))
    assert x.shape == (5, 3, 48, 48) and x.dtype == torch.float32 and 0 <= x.min() and x.max() <= 1
    x_hat, mu, logvar = vae(x)
    assert x_hat.shape == x.shape and mu.shape == (5, 4) and logvar.shape == (5, 4)
    assert x_hat.min() >= 0 and x_hat.max() <= 1
    assert torch.all(logvar >= math.log(1e-3) - 1e-6)
    assert vae.encode_mean(np.zeros((3, 48, 48, 3), np.uint8)).shape == (3, 4)


def test_to_tensor_layout():
    frame = np.zeros((1, 48, 48, 3), np.uint8)
    frame[0, 1, 2, 0] = 255  # row 1, column 2, red
    x = to_tensor(frame)
    assert x[0, 0, 1, 2] == 1.0 and x.sum() == 1.0


def test_elbo_terms():
    x = torch.rand(8, 3, 48, 48)
    zeros = torch.zeros(8, 4)
    # perfect reconstruction and posterior = prior: -ELBO = 0
    loss, recon, kl = beta_elbo_loss(x, x, zeros, zeros, beta=20.0)
    assert loss.item() == 0 and recon.item() == 0 and kl.item() == 0
    # recon: squared error summed over the 6912 values, mean over images
    loss, recon, kl = beta_elbo_loss(x, x + 0.1, zeros, zeros, beta=20.0)
    assert math.isclose(recon.item(), 6912 * 0.01, rel_tol=1e-4)
    # KL of N(mu, 1) to N(0, 1) is |mu|^2 / 2, summed over dims; loss = recon + beta * KL
    mu = torch.ones(8, 4)
    loss, recon, kl = beta_elbo_loss(x, x, mu, zeros, beta=20.0)
    assert math.isclose(kl.item(), 2.0, rel_tol=1e-6) and math.isclose(loss.item(), 40.0, rel_tol=1e-6)
    # KL of N(0, sigma^2) with log sigma^2 = log(1e-3): 1/2 (1e-3 - log 1e-3 - 1) per dim, positive
    _, _, kl = beta_elbo_loss(x, x, zeros, torch.full((8, 4), math.log(1e-3)), beta=1.0)
    assert math.isclose(kl.item(), 4 * 0.5 * (1e-3 - math.log(1e-3) - 1), rel_tol=1e-5)


def test_evaluation_is_deterministic_and_training_lowers_it():
    torch.manual_seed(0)
    vae = ConvVAE(4)
    trainer = VAETrainer(vae, beta=5.0, lr=1e-3)
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (32, 48, 48, 3), dtype=np.uint8)
    first, again = trainer.evaluate([frames]), trainer.evaluate([frames])
    assert first == again  # z = mu in eval mode, no sampling
    assert first.neg_elbo > 0 and math.isclose(first.neg_elbo, first.recon + 5.0 * first.kl, rel_tol=1e-5)
    for _ in range(30):
        trainer.train_step(frames)
    assert trainer.evaluate([frames]).neg_elbo < first.neg_elbo
