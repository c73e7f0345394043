import math

import numpy as np
import torch

from torch.nn import functional as F

from rig.conventions import CONVENTIONS
from rig.vae import ConvVAE, VAETrainer, elbo_terms, to_tensor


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
    # perfect reconstruction and posterior = prior: both terms 0
    sse, kl = elbo_terms(x, x, zeros, zeros)
    assert sse.item() == 0 and kl.item() == 0
    # SSE: squared error summed over the 6912 values, mean over images
    sse, _ = elbo_terms(x, x + 0.1, zeros, zeros)
    assert math.isclose(sse.item(), 6912 * 0.01, rel_tol=1e-4)
    # KL of N(mu, 1) to N(0, 1) is |mu|^2 / 2, summed over dims
    _, kl = elbo_terms(x, x, torch.ones(8, 4), zeros)
    assert math.isclose(kl.item(), 2.0, rel_tol=1e-6)
    # KL of N(0, sigma^2) with log sigma^2 = log(1e-3): 1/2 (1e-3 - log 1e-3 - 1) per dim, positive
    _, kl = elbo_terms(x, x, zeros, torch.full((8, 4), math.log(1e-3)))
    assert math.isclose(kl.item(), 4 * 0.5 * (1e-3 - math.log(1e-3) - 1), rel_tol=1e-5)


def test_reference_units_are_rlkits_batch_summed_loss():
    """rlkit on PyTorch 1.0-1.6: mse_loss(..., 'elementwise_mean') summed the squared error over a test batch
    of 128 images, and added beta = 20 times the batch-mean KL. The reference convention measures exactly that,
    whatever batch size the measurement itself uses."""
    torch.manual_seed(0)
    vae = ConvVAE(4)
    frames = np.random.default_rng(0).integers(0, 256, (128, 48, 48, 3), dtype=np.uint8)
    x = to_tensor(frames)
    vae.eval()
    with torch.no_grad():
        x_hat, mu, logvar = vae(x, sample=False)
        kl = 0.5 * (mu.pow(2) + logvar.exp() - logvar - 1).sum(dim=1).mean()
        rlkit = F.mse_loss(x_hat, x, reduction="sum") + 20.0 * kl
    trainer = VAETrainer(vae, beta=20.0, lr=1e-3, convention="reference")
    terms = trainer.evaluate([frames[:32], frames[32:64], frames[64:96], frames[96:]])  # smaller batches, same L
    assert math.isclose(terms.neg_elbo, rlkit.item(), rel_tol=1e-4)
    assert math.isclose(terms.recon, 128 * terms.sse, rel_tol=1e-6)
    assert math.isclose(terms.neg_elbo_in("per-image"), terms.sse + 20.0 * terms.kl, rel_tol=1e-6)
    per_image = VAETrainer(vae, beta=20.0, lr=1e-3, convention="per-image").evaluate([frames])
    assert math.isclose(per_image.neg_elbo, terms.neg_elbo_in("per-image"), rel_tol=1e-4)
    assert (CONVENTIONS["reference"].pretrain_weight, CONVENTIONS["reference"].online_weight) == (64, 128)


def test_training_weighs_reconstruction_by_the_phases_batch():
    """Pretraining minimises 64 * SSE + beta * KL, fine-tuning 128 * SSE + beta * KL: the reference's batches."""
    frames = np.random.default_rng(1).integers(0, 256, (16, 48, 48, 3), dtype=np.uint8)
    losses = {}
    for pretraining in (True, False):
        torch.manual_seed(0)
        vae = ConvVAE(4)
        trainer = VAETrainer(vae, beta=20.0, lr=0.0)  # lr 0: the loss of the untouched VAE
        torch.manual_seed(1)
        losses[pretraining] = trainer.train_step(frames, pretraining=pretraining)
    torch.manual_seed(0)
    vae = ConvVAE(4)
    vae.train()
    torch.manual_seed(1)
    sse, kl = elbo_terms(to_tensor(frames), *vae(to_tensor(frames)))
    assert math.isclose(losses[True], 64 * sse.item() + 20 * kl.item(), rel_tol=1e-5)
    assert math.isclose(losses[False], 128 * sse.item() + 20 * kl.item(), rel_tol=1e-5)


def test_evaluation_is_deterministic_and_training_lowers_it():
    torch.manual_seed(0)
    vae = ConvVAE(4)
    trainer = VAETrainer(vae, beta=20.0, lr=1e-3)
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (32, 48, 48, 3), dtype=np.uint8)
    first, again = trainer.evaluate([frames]), trainer.evaluate([frames])
    assert first == again  # z = mu in eval mode, no sampling
    assert first.neg_elbo > 0 and math.isclose(first.neg_elbo, first.recon + 20.0 * first.kl, rel_tol=1e-5)
    for _ in range(30):
        trainer.train_step(frames)
    assert trainer.evaluate([frames]).neg_elbo < first.neg_elbo


def test_bfloat16_changes_l_by_well_under_a_percent():
    """The same weights measured in bfloat16 and in float32: L and the latents the rewards use agree closely,
    and everything the rest of the run sees stays float32."""
    torch.manual_seed(0)
    fp32, bf16 = ConvVAE(4), ConvVAE(4, bf16=True)
    bf16.load_state_dict(fp32.state_dict())
    frames = np.random.default_rng(0).integers(0, 256, (256, 48, 48, 3), dtype=np.uint8)
    terms = [VAETrainer(vae, beta=20.0, lr=1e-3).evaluate([frames[:128], frames[128:]]) for vae in (fp32, bf16)]
    assert abs(terms[1].neg_elbo / terms[0].neg_elbo - 1) < 0.005
    assert abs(terms[1].kl / terms[0].kl - 1) < 0.01
    z = [vae.encode_mean(frames) for vae in (fp32, bf16)]
    assert z[1].dtype == np.float32 and np.abs(z[1] - z[0]).max() < 0.02 * np.abs(z[0]).max()
    x_hat, mu, logvar = bf16(to_tensor(frames[:8]))
    assert x_hat.dtype == mu.dtype == logvar.dtype == torch.float32
    # a training step in bfloat16 lowers L on its batch as float32's does
    trainer = VAETrainer(bf16, beta=20.0, lr=1e-3)
    losses = [trainer.train_step(frames[:64]) for _ in range(5)]
    assert losses[-1] < losses[0]


def test_subpixel_kernel_computes_the_transposed_convolution():
    """A stride-s transposed convolution with kernel m * s is a stride-1 convolution into s^2 interleaved
    images, whatever the weights."""
    from rig.vae import depth_to_space, subpixel_kernel

    torch.manual_seed(0)
    for c_in, c_out, k, s in ((16, 3, 6, 3), (4, 2, 4, 2), (3, 5, 3, 1)):
        deconv = torch.nn.ConvTranspose2d(c_in, c_out, k, stride=s)
        x = torch.randn(2, c_in, 5, 5)
        weight, bias = subpixel_kernel(deconv)
        y = depth_to_space(F.conv2d(x, weight, bias, padding=weight.shape[-1] - 1), s)
        torch.testing.assert_close(y, deconv(x), rtol=1e-5, atol=1e-5)


def test_subpixel_tensor_is_the_images_in_the_decoders_layout():
    from rig.vae import depth_to_space, to_subpixel_tensor

    frames = np.random.default_rng(0).integers(0, 256, (3, 48, 48, 3), dtype=np.uint8)
    sub = to_subpixel_tensor(frames, 3)
    assert sub.shape == (3, 27, 16, 16) and sub.is_contiguous(memory_format=torch.channels_last)
    assert torch.equal(depth_to_space(sub, 3), to_tensor(frames))
    assert sub[1, (2 * 3 + 1) * 3 + 0, 4, 5] == frames[1, 3 * 4 + 2, 3 * 5 + 1, 0] / 255.0  # r_h 2, r_w 1, red


def test_the_fast_path_computes_the_earlier_paths_l_and_gradients():
    """The same weights and the same draws give the same L, terms and gradients on both paths, in training
    (z sampled) and in the measurement (z = mu); the images they decode agree too."""
    torch.manual_seed(0)
    earlier, fast = ConvVAE(4, fast=False), ConvVAE(4)
    fast.load_state_dict(earlier.state_dict())
    frames = np.random.default_rng(0).integers(0, 256, (16, 48, 48, 3), dtype=np.uint8)
    for sample in (True, False):
        results = []
        for vae in (earlier, fast):
            vae.zero_grad()
            torch.manual_seed(1)
            sse, kl = vae.sse_and_kl(frames, sample)
            (128 * sse + 20.0 * kl).backward()
            results.append((sse, kl, {name: p.grad for name, p in vae.named_parameters()}))
        (sse_e, kl_e, grads_e), (sse_f, kl_f, grads_f) = results
        torch.testing.assert_close(sse_f, sse_e, rtol=1e-5, atol=0)
        torch.testing.assert_close(kl_f, kl_e, rtol=1e-6, atol=0)
        for name in grads_e:
            torch.testing.assert_close(grads_f[name], grads_e[name], rtol=1e-4, atol=1e-4 * grads_e[name].abs().max(),
                                       msg=name)
    z = torch.randn(4, 4)
    torch.testing.assert_close(fast.decode(z), earlier.decode(z), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(fast.encode_mean(frames), earlier.encode_mean(frames), rtol=1e-5, atol=1e-6)
