"""No return to a state of this episode, wherever a move to a new one exists (`eval.avoid_revisits`).

A greedy controller is a fixed function of the state, so once it comes back to a state it has been in, it repeats the
same loop until the time limit: the straddle 2-cycle of `target1` and the pushes against a wall of `target5_block`
(experiments/targets.md) are such loops. This rule removes, at decision time, every action whose successor is a state
the environment has already visited in its episode, unless every action's is; the controller then picks its best
remaining action. The state is the particles' positions (a delivered particle stays on the target, so the positions
determine which are delivered), and an action that changes nothing leads back to the current state, so it is ruled
out too. Like the shield, it looks one step ahead with the env's own `successors`.
"""

from __future__ import annotations

import torch


class RevisitGuard:
    """The episode's visited states per environment, as voxel indices (B, max_steps + 1, P), -1 where unused."""

    def __init__(self):
        self.env = None

    def _bind(self, env) -> None:
        self.env = env
        self.history = torch.full((env.num_envs, env.max_steps + 1, env.positions.shape[1]), -1, dtype=torch.long,
                                  device=env.device)
        self.rows = torch.arange(env.num_envs, device=env.device)

    def revisits(self, env, after: torch.Tensor) -> torch.Tensor:
        """(B, A) bool: the actions whose successor state the environment has been in during this episode; `after`
        (B, P, A): each particle's flat voxel after each action, as `env.successors` gives it (the caller has it
        already). Call once per decision, before the step: it records the current state."""
        if self.env is not env:
            self._bind(env)
        starting = env.steps == 0
        self.history.masked_fill_(starting[:, None, None], -1)  # a new episode forgets the last one
        current = (env.positions * env.strides).sum(-1)  # (B, P)
        self.history[self.rows, env.steps] = current
        after = torch.where(env.delivered[..., None], current[..., None], after)  # delivered particles stay
        cells = after.transpose(1, 2)  # (B, A, P)
        return (cells[:, :, None, :] == self.history[:, None, :, :]).all(-1).any(-1)  # (B, A, T, P) -> (B, A)

    def restrict(self, env, after: torch.Tensor, allowed: torch.Tensor | None) -> torch.Tensor:
        """(B, A) bool: the `allowed` actions (all when None) that lead to a new state, or all of `allowed` where
        none of them does; `after` as for `revisits`."""
        if allowed is None:
            allowed = torch.ones(env.num_envs, len(env.moves), dtype=torch.bool, device=env.device)
        fresh = allowed & ~self.revisits(env, after)
        return torch.where(fresh.any(1, keepdim=True), fresh, allowed)
