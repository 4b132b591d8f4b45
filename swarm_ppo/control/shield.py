"""The one-step shield: no move that makes an undelivered particle collide, wherever a safe one exists.

At decision time (`eval.shield`) it filters any controller that scores every action; in training (`ppo.shield`) the
policy samples among the safe actions and the PPO update masks the same actions, so the ratio and the entropy are
those of the distribution that acted (invalid-action masking). A collision is what `SwarmEnv.step` counts: the env's
own `successors` decide it.
"""

from __future__ import annotations

import torch


def safe_actions(env) -> torch.Tensor:
    """(B, A) bool: the actions under which no undelivered particle collides (enters or stays in an obstacle in `pass`
    mode, is refused by one in `block` mode); all True in an environment where no action is safe, so that the shield
    never leaves a controller without a move."""
    _, hit = env.successors(env.positions[:, :, None, :], env.map_index, env.moves)  # (B, P, A)
    return safe_given(hit, env.delivered)


def safe_given(hit: torch.Tensor, delivered: torch.Tensor) -> torch.Tensor:
    """`safe_actions` from the collisions hit (B, P, A) a controller has already computed and delivered (B, P)."""
    unsafe = (hit & ~delivered[..., None]).any(1)  # delivered particles do not move (env.step)
    return ~unsafe | unsafe.all(1, keepdim=True)


def mask_unsafe(logits: torch.Tensor, safe: torch.Tensor) -> torch.Tensor:
    """(B, A) logits with the unsafe actions at the lowest finite value: probability 0 after the softmax, and finite
    log-probabilities, so entropies and KL terms stay defined (0 * log 0 counts as 0)."""
    return logits.masked_fill(~safe, torch.finfo(logits.dtype).min)
