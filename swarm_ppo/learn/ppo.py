"""PPO pieces (paper eq. 5-7): advantage estimation, the clipped loss, and reward normalisation."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch.distributions import Categorical

from swarm_ppo.core.config import PPOConfig


def gae(rewards: torch.Tensor, values: torch.Tensor, terminated: torch.Tensor, truncated: torch.Tensor,
        final_values: torch.Tensor, last_values: torch.Tensor, gamma: float, lam: float) -> torch.Tensor:
    """Generalised advantage estimates (T, B) for a rollout of T steps in B environments.

    rewards, values, terminated, truncated, final_values: (T, B); last_values: (B,) value of the
    observation after the last step. After a terminated step the future is worth 0; after a
    truncated step (the time limit, not the task, ended it) it is worth V(final observation), the
    value of the state the episode was cut at. Either way the advantage chain stops there.
    """
    steps = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(last_values)
    next_values = last_values
    for t in reversed(range(steps)):
        done = (terminated[t] | truncated[t]).float()
        future = torch.where(truncated[t], final_values[t], next_values * (1.0 - done))
        delta = rewards[t] + gamma * future - values[t]
        running = delta + gamma * lam * (1.0 - done) * running
        advantages[t] = running
        next_values = values[t]
    return advantages


@dataclass
class LossTerms:
    total: torch.Tensor  # -(L^CLIP - c1 L^VF + c2 S), the quantity minimised
    policy: torch.Tensor  # -L^CLIP
    value: torch.Tensor  # L^VF
    entropy: torch.Tensor  # S
    approx_kl: torch.Tensor
    clip_fraction: torch.Tensor


def normalize_advantages(advantages: torch.Tensor) -> torch.Tensor:
    """Zero mean, unit standard deviation over one minibatch (ppo.normalize_advantages)."""
    return (advantages - advantages.mean()) / (advantages.std() + 1e-8)


def ppo_loss(logits: torch.Tensor, values: torch.Tensor, actions: torch.Tensor, old_log_probs: torch.Tensor,
             advantages: torch.Tensor, returns: torch.Tensor, cfg: PPOConfig) -> LossTerms:
    """Eq. 7: L^{CLIP+VF+S} = E[L^CLIP - c1 L^VF + c2 S], returned negated for gradient descent; L^VF is the
    squared error of the value against the return (no value clipping).

    The expectations are means over the samples given; `advantages` are used as given (the trainer
    normalises them over the whole minibatch first, so that a minibatch split into microbatches has
    the same loss: the microbatch means weighted by their share of the minibatch)."""
    dist = Categorical(logits=logits, validate_args=False)  # non-finite logits reach the loss check
    log_ratio = dist.log_prob(actions) - old_log_probs
    ratio = log_ratio.exp()  # r_t(theta), eq. 6
    clipped = ratio.clamp(1.0 - cfg.clip_eps, 1.0 + cfg.clip_eps)
    l_clip = torch.min(ratio * advantages, clipped * advantages).mean()  # eq. 5
    l_vf = 0.5 * ((values - returns) ** 2).mean()
    entropy = dist.entropy().mean()
    total = -(l_clip - cfg.value_coef * l_vf + cfg.entropy_coef * entropy)
    with torch.no_grad():
        approx_kl = ((ratio - 1.0) - log_ratio).mean()  # the low-variance k3 estimator
        clip_fraction = ((ratio - 1.0).abs() > cfg.clip_eps).float().mean()
    return LossTerms(total, -l_clip, l_vf, entropy, approx_kl, clip_fraction)


class ReturnNormalizer:
    """Scales rewards by a running standard deviation of the discounted return ("the rewards are
    normalized", §4.1). Rewards are not shifted, so the sign of each reward is kept."""

    def __init__(self, num_envs: int, gamma: float, device: torch.device | str = "cpu", epsilon: float = 1e-8):
        self.gamma, self.epsilon = gamma, epsilon
        self.returns = torch.zeros(num_envs, dtype=torch.float64, device=device)  # (B,) running returns
        self.mean = torch.zeros((), dtype=torch.float64, device=device)
        self.var = torch.ones((), dtype=torch.float64, device=device)
        self.count = torch.full((), epsilon, dtype=torch.float64, device=device)

    def __call__(self, rewards: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        """rewards, done: (B,). Updates the statistics and returns the scaled rewards."""
        self.returns = self.returns * self.gamma + rewards.double()
        self._update(self.returns)
        self.returns = torch.where(done, 0.0, self.returns)
        return (rewards.double() / torch.sqrt(self.var + self.epsilon)).to(rewards.dtype)

    def _update(self, x: torch.Tensor) -> None:
        # Chan et al.'s parallel combination of (mean, var, count) with a batch's moments.
        batch_mean, batch_var, n = x.mean(), x.var(unbiased=False), x.numel()
        delta = batch_mean - self.mean
        total = self.count + n
        self.mean = self.mean + delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta**2 * self.count * n / total) / total
        self.count = total

    def state_dict(self) -> dict:
        return {"returns": self.returns, "mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, state: dict) -> None:
        for key in ("returns", "mean", "var", "count"):
            setattr(self, key, state[key].to(self.returns.device))
