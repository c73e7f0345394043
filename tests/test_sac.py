import math

import torch
from torch.distributions import Normal, TanhTransform, TransformedDistribution

from rig.buffer import Batch
from rig.sac import SAC


def make_batch(n=64, d=3, action_dim=2, seed=0, done=None):
    g = torch.Generator().manual_seed(seed)
    return Batch(obs=torch.randn(n, d, generator=g), goal=torch.randn(n, d, generator=g),
                 action=torch.rand(n, action_dim, generator=g) * 2 - 1, reward=-torch.rand(n, generator=g),
                 next_obs=torch.randn(n, d, generator=g), done=torch.zeros(n) if done is None else done)


def make_sac(**kw):
    torch.manual_seed(0)
    args = dict(policy_lr=1e-3, q_lr=1e-3, alpha_lr=1e-3, gamma=0.99, tau=0.005)
    return SAC(3, 2, (32, 32), **{**args, **kw})


def test_log_prob_matches_torch_distributions():
    sac = make_sac()
    state = torch.randn(16, 6)
    torch.manual_seed(1)
    action, log_prob = sac.policy(state)
    mean, log_std = sac.policy.head(sac.policy.hidden(state)).chunk(2, dim=-1)
    dist = TransformedDistribution(Normal(mean, log_std.clamp(-20, 2).exp()), [TanhTransform()])
    expected = dist.log_prob(action.clamp(-1 + 1e-6, 1 - 1e-6)).sum(-1)
    torch.testing.assert_close(log_prob, expected, atol=1e-3, rtol=1e-3)
    assert torch.all(action.abs() < 1)


def expected_q_loss(sac, batch, seed):
    """0.5 * sum_k mean (Q_k(s, a) - y)^2 with y = r + gamma (1 - done) (min_k Q'_k(s', a') - alpha log pi(a'|s'))."""
    state = torch.cat([batch.obs, batch.goal], 1)
    next_state = torch.cat([batch.next_obs, batch.goal], 1)
    with torch.no_grad():
        torch.manual_seed(seed)
        next_action, next_log_prob = sac.policy(next_state)
        q1, q2 = sac.q_target(next_state, next_action)
        y = batch.reward + 0.99 * (1 - batch.done) * (torch.minimum(q1, q2) - 1.0 * next_log_prob)  # alpha = 1
        q = sac.q(state, batch.action)
        return 0.5 * ((q[0] - y) ** 2).mean() + 0.5 * ((q[1] - y) ** 2).mean()


def perturbed_targets(sac):
    """Moves the target Qs away from the online Qs, so a loss that used the wrong net would show."""
    with torch.no_grad():
        for p in sac.q_target.parameters():
            p.add_(0.3 * torch.randn_like(p))


def test_q_loss_is_the_bellman_error_against_the_target_net():
    sac = make_sac(q_lr=0.0, policy_lr=0.0, alpha_lr=0.0)  # no step changes the networks
    perturbed_targets(sac)
    batch = make_batch()
    expected = expected_q_loss(sac, batch, seed=5)
    torch.manual_seed(5)
    torch.testing.assert_close(sac.update(batch).q, expected)


def test_terminal_transitions_are_not_bootstrapped():
    sac = make_sac(q_lr=0.0, policy_lr=0.0, alpha_lr=0.0)
    perturbed_targets(sac)
    done = (torch.arange(64) % 2).float()
    batch = make_batch(done=done)
    expected = expected_q_loss(sac, batch, seed=5)
    assert not torch.isclose(expected, expected_q_loss(sac, make_batch(), seed=5))  # the mask matters here
    torch.manual_seed(5)
    torch.testing.assert_close(sac.update(batch).q, expected)


def test_polyak_update_is_exact():
    """theta' <- (1 - tau) theta' + tau theta after the gradient step, with tau = 0.01."""
    sac = make_sac(tau=0.01)
    perturbed_targets(sac)
    before = [p.clone() for p in sac.q_target.parameters()]
    sac.update(make_batch())
    for old, online, new in zip(before, sac.q.parameters(), sac.q_target.parameters()):
        torch.testing.assert_close(new, 0.99 * old + 0.01 * online, rtol=1e-6, atol=1e-7)


def test_twin_qs_are_independent():
    sac = make_sac()
    q = sac.q(torch.randn(10, 6), torch.rand(10, 2))
    assert q.shape == (2, 10) and not torch.allclose(q[0], q[1])


def test_updates_fit_q_and_targets_trail_the_online_qs():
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


def test_bfloat16_keeps_q_values_apart_at_large_magnitudes():
    """Q near -200 in bfloat16 moves in steps of 1: the output layer stays float32, so Q resolves
    the inputs' differences (a spread of about 1 here) and agrees with float32 closely."""
    qs = {}
    for bf16 in (False, True):
        sac = make_sac(bf16=bf16)
        with torch.no_grad():
            sac.q.head.bias.fill_(-200.0)
        g = torch.Generator().manual_seed(0)
        state, action = torch.randn(1000, 6, generator=g), torch.rand(1000, 2, generator=g) * 2 - 1
        with torch.no_grad(), sac._precision():
            qs[bf16] = sac.q(state, action)
    assert qs[True].dtype == torch.float32 and (qs[False] < -150).all()
    assert qs[True][0].unique().numel() > 900
    assert (qs[True] - qs[False]).abs().max() < 0.05


def test_every_loss_comes_from_the_same_parameters_and_reaches_only_its_own():
    """As rlkit's SACTrainer: Q, policy and alpha losses from the parameters before the step, each parameter
    with the gradient of its own loss alone (the policy's loss moves no Q weight)."""
    sac = make_sac(q_lr=0.0, policy_lr=0.0, alpha_lr=0.0)  # the step changes nothing: .grad holds what it used
    with torch.no_grad():
        sac.log_alpha.fill_(-0.7)  # alpha != 1, so a loss that took the wrong alpha would show
    batch = make_batch()
    torch.manual_seed(5)
    sac.update(batch)
    got = {name: p.grad.clone() for name, p in [*sac.q.named_parameters(prefix="q"),
                                               *sac.policy.named_parameters(prefix="policy")]}
    got["log_alpha"] = sac.log_alpha.grad.clone()

    state, next_state = torch.cat([batch.obs, batch.goal], 1), torch.cat([batch.next_obs, batch.goal], 1)
    alpha = math.exp(-0.7)
    torch.manual_seed(5)
    with torch.no_grad():
        next_action, next_log_prob = sac.policy(next_state)
        y = batch.reward + 0.99 * (sac.q_target(next_state, next_action).min(0).values - alpha * next_log_prob)
    q_loss = 0.5 * ((sac.q(state, batch.action) - y) ** 2).mean(1).sum()
    action, log_prob = sac.policy(state)
    policy_loss = (alpha * log_prob - sac.q(state, action).min(0).values).mean()
    alpha_loss = -(sac.log_alpha * (log_prob.detach() - 2.0)).mean()  # target entropy -|A| = -2
    q_params, policy_params = list(sac.q.parameters()), list(sac.policy.parameters())
    expected = dict(zip([n for n, _ in sac.q.named_parameters(prefix="q")], torch.autograd.grad(q_loss, q_params,
                                                                                               retain_graph=True)))
    expected.update(zip([n for n, _ in sac.policy.named_parameters(prefix="policy")],
                        torch.autograd.grad(policy_loss, policy_params, retain_graph=True)))
    expected["log_alpha"] = torch.autograd.grad(alpha_loss, sac.log_alpha)[0]
    assert got.keys() == expected.keys()
    for name in got:
        torch.testing.assert_close(got[name], expected[name], rtol=1e-5, atol=1e-6, msg=name)
