"""GAE, the clipped loss and the return normaliser against plain references and hand-computed cases."""

import numpy as np
import pytest
import torch
from torch.distributions import Categorical

from swarm_ppo.core.config import PPOConfig
from swarm_ppo.learn.ppo import ReturnNormalizer, gae, ppo_loss


def reference_gae(rewards, values, terminated, truncated, final_values, last_values, gamma, lam):
    """One environment at a time, one step at a time, in plain Python."""
    steps, envs = len(rewards), len(rewards[0])
    adv = np.zeros((steps, envs))
    for b in range(envs):
        running = 0.0
        for t in reversed(range(steps)):
            if terminated[t][b]:
                future, running = 0.0, 0.0
            elif truncated[t][b]:
                future, running = final_values[t][b], 0.0
            else:
                future = values[t + 1][b] if t + 1 < steps else last_values[b]
            delta = rewards[t][b] + gamma * future - values[t][b]
            running = delta + gamma * lam * running
            adv[t, b] = running
    return adv


def test_gae_matches_reference_loop():
    g = torch.Generator().manual_seed(0)
    steps, envs = 17, 5
    rewards = torch.randn(steps, envs, generator=g)
    values = torch.randn(steps, envs, generator=g)
    ends = torch.rand(steps, envs, generator=g)
    terminated, truncated = ends < 0.1, (ends >= 0.1) & (ends < 0.2)
    final_values = torch.where(truncated, torch.randn(steps, envs, generator=g), 0.0)
    last = torch.randn(envs, generator=g)
    got = gae(rewards, values, terminated, truncated, final_values, last, 0.97, 0.9)
    want = reference_gae(rewards.tolist(), values.tolist(), terminated.tolist(), truncated.tolist(),
                         final_values.tolist(), last.tolist(), 0.97, 0.9)
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-5, atol=1e-5)
    assert terminated.any() and truncated.any()


def test_truncation_bootstraps_termination_does_not():
    # One env, three steps, reward 1 each; the episode ends at the last step with V(final obs) = 0.5.
    # With lambda = 1 the advantage at t=0 is the discounted return minus V(s0) = 0.
    rewards = torch.ones(3, 1)
    values = torch.zeros(3, 1)
    end = torch.tensor([[False], [False], [True]])
    final_values = torch.tensor([[0.0], [0.0], [0.5]])
    last = torch.tensor([9.0])  # value of the next episode's first obs: must never leak in
    gamma = 0.9
    terminated = gae(rewards, values, end, ~end & False, final_values, last, gamma, 1.0)
    truncated = gae(rewards, values, ~end & False, end, final_values, last, gamma, 1.0)
    assert terminated[0, 0].item() == pytest.approx(1 + 0.9 + 0.81)
    assert truncated[0, 0].item() == pytest.approx(1 + 0.9 + 0.81 + 0.729 * 0.5)
    # without any end, the rollout bootstraps from last_values instead
    running = gae(rewards, values, ~end & False, ~end & False, final_values, last, gamma, 1.0)
    assert running[0, 0].item() == pytest.approx(1 + 0.9 + 0.81 + 0.729 * 9.0)


def test_ppo_loss_hand_computed():
    cfg = PPOConfig(clip_eps=0.2, value_coef=0.5, entropy_coef=0.01, normalize_advantages=False)
    old_logits = torch.zeros(2, 3)  # uniform old policy
    logits = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    actions = torch.tensor([0, 1])
    old_lp = Categorical(logits=old_logits).log_prob(actions)
    adv = torch.tensor([1.0, -1.0])
    values, returns = torch.tensor([0.5, 0.0]), torch.tensor([1.0, 1.0])
    t = ppo_loss(logits, values, actions, old_lp, adv, returns, cfg)
    p0 = np.e / (np.e + 2)
    r0 = p0 / (1 / 3)  # = 1.73 > 1.2: clipped for the positive advantage
    assert r0 > 1.2
    l_clip = (min(r0 * 1.0, 1.2 * 1.0) + (-1.0)) / 2  # second sample: ratio 1
    l_vf = 0.5 * ((0.5 - 1) ** 2 + 1) / 2
    ent = (-(p0 * np.log(p0) + 2 * (1 - p0) / 2 * np.log((1 - p0) / 2)) + np.log(3)) / 2
    assert t.policy.item() == pytest.approx(-l_clip, rel=1e-5)
    assert t.value.item() == pytest.approx(l_vf, rel=1e-5)
    assert t.entropy.item() == pytest.approx(ent, rel=1e-5)
    assert t.total.item() == pytest.approx(-(l_clip - 0.5 * l_vf + 0.01 * ent), rel=1e-5)
    assert t.clip_fraction.item() == pytest.approx(0.5)


def test_return_normalizer_matches_numpy():
    rng = np.random.default_rng(0)
    envs, gamma = 4, 0.9
    norm = ReturnNormalizer(envs, gamma)
    returns, history = np.zeros(envs), []
    for _ in range(50):
        r = rng.normal(-3, 10, envs)
        done = rng.random(envs) < 0.1
        scaled = norm(torch.tensor(r, dtype=torch.float32), torch.tensor(done)).numpy()
        returns = returns * gamma + r
        history.extend(returns)
        np.testing.assert_allclose(scaled, r / np.sqrt(np.var(history) + 1e-8), rtol=1e-4)
        returns[done] = 0.0
