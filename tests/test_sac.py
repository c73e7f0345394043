import math

import torch
from torch.distributions import Normal, TanhTransform, TransformedDistribution

from rig.buffer import Batch
from rig.sac import SAC


def make_batch(n=64, d=3, action_dim=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return Batch(obs=torch.randn(n, d, generator=g), goal=torch.randn(n, d, generator=g),
                 action=torch.rand(n, action_dim, generator=g) * 2 - 1, reward=-torch.rand(n, generator=g),
                 next_obs=torch.randn(n, d, generator=g))


def make_sac(**kw):
    torch.manual_seed(0)
    args = dict(policy_lr=1e-3, q_lr=1e-3, alpha_lr=1e-3, gamma=0.99, tau=0.005)
    return SAC(3, 2, (32, 32), **{**args, **kw})


def test_log_prob_matches_torch_distributions():
    sac = make_sac()
    state = torch.randn(16, 6)
    torch.manual_seed(1)
    action, log_prob = sac.policy(state)
    mean, log_std = sac.policy.net(state).chunk(2, dim=-1)
    dist = TransformedDistribution(Normal(mean, log_std.clamp(-20, 2).exp()), [TanhTransform()])
    expected = dist.log_prob(action.clamp(-1 + 1e-6, 1 - 1e-6)).sum(-1)
    torch.testing.assert_close(log_prob, expected, atol=1e-3, rtol=1e-3)
    assert torch.all(action.abs() < 1)


def test_q_loss_is_the_bellman_error_on_a_fixed_batch():
    sac = make_sac(q_lr=0.0, policy_lr=0.0, alpha_lr=0.0)  # no step changes the networks
    batch = make_batch()
    state = torch.cat([batch.obs, batch.goal], 1)
    next_state = torch.cat([batch.next_obs, batch.goal], 1)
    torch.manual_seed(5)
    next_action, next_log_prob = sac.policy(next_state)
    q1, q2 = sac.q_target(next_state, next_action)
    y = batch.reward + 0.99 * (torch.minimum(q1, q2) - 1.0 * next_log_prob)  # alpha = exp(0) = 1
    q = sac.q(state, batch.action)
    expected = 0.5 * ((q[0] - y) ** 2).mean() + 0.5 * ((q[1] - y) ** 2).mean()
    torch.manual_seed(5)
    losses = sac.update(batch)
    torch.testing.assert_close(losses.q, expected.detach())


def test_twin_qs_are_independent():
    sac = make_sac()
    q = sac.q(torch.randn(10, 6), torch.rand(10, 2))
    assert q.shape == (2, 10) and not torch.allclose(q[0], q[1])


def test_updates_fit_q_and_polyak_targets():
    sac = make_sac(tau=0.5, gamma=0.0)  # y = r: a fixed regression target
    batch = make_batch()
    first = sac.update(batch)
    for _ in range(200):
        last = sac.update(batch)
    assert last.q < first.q / 2
    # targets trail the online Qs by Polyak averaging, without gradients of their own
    assert all(not p.requires_grad for p in sac.q_target.parameters())
    gap = max((p - t).abs().max().item() for p, t in zip(sac.q.parameters(), sac.q_target.parameters()))
    assert gap < 1e-2


def test_alpha_moves_towards_target_entropy():
    sac = make_sac(alpha_lr=1e-2)
    for _ in range(50):
        sac.update(make_batch())
    # the initial policy's entropy is above -|A|, so alpha must fall
    assert sac.log_alpha.exp().item() < 1.0 and math.isfinite(sac.log_alpha.item())


def test_bfloat16_matches_float32_closely():
    batch = make_batch()
    losses = []
    for bf16 in (False, True):
        sac = make_sac(bf16=bf16)
        torch.manual_seed(3)
        losses.append(sac.update(batch))
        assert sac.act(batch.obs, batch.goal).dtype == torch.float32
    torch.testing.assert_close(losses[1].q, losses[0].q, rtol=0.05, atol=0.0)
    torch.testing.assert_close(losses[1].policy, losses[0].policy, rtol=0.05, atol=0.0)
