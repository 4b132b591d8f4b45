"""No return to a state of this episode, wherever a move to a new one exists (`eval.avoid_revisits`).

A greedy controller is a fixed function of the state, so once it comes back to a state it has been in, it repeats the
same loop until the time limit: the straddle 2-cycle of `target1` and the pushes against a wall of `target5_block`
(experiments/targets.md) are such loops. This rule removes, at decision time, every action whose successor is a state
the environment has already visited in its episode, unless every action's is; the controller then picks its best
remaining action. The state is the particles' positions (a delivered particle stays on the target, so the positions
determine which are delivered), and an action that changes nothing leads back to the current state, so it is ruled
out too. Like the shield, it looks one step ahead with the env's own `successors`.

Under drift (docs/drift.md) the loop argument breaks: a flow carry or a kick moves the swarm off the fixed function's
path, and returning to a state seen before the drift is then how the controller recovers, not a loop (measured: the
shipped nav_scale.pt on 20³ vessels at Brownian 0.1 delivers less with the guard than without it). So the guard
forgets an environment's history whenever its state is none of the successors it predicted for it one step before
(the drift moved a particle, or the field slipped): the loops it breaks are the ones the controller makes between
two perturbations. Without drift the state is always one of them, and nothing is ever forgotten.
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
        self.predicted = None  # (B, P, A): last decision's successors, to notice a drift

    def revisits(self, env, after: torch.Tensor) -> torch.Tensor:
        """(B, A) bool: the actions whose successor state the environment has been in during this episode; `after`
        (B, P, A): each particle's flat voxel after each action, as `env.successors` gives it (the caller has it
        already). Call once per decision, before the step: it records the current state."""
        if self.env is not env:
            self._bind(env)
        starting = env.steps == 0
        current = (env.positions * env.strides).sum(-1)  # (B, P)
        if self.predicted is not None:  # drifted: the state is none of the successors predicted a step ago
            starting = starting | ~(self.predicted == current[..., None]).all(1).any(1)
        self.history.masked_fill_(starting[:, None, None], -1)  # a new episode (or a drift) forgets the history
        self.history[self.rows, env.steps] = current
        after = torch.where(env.delivered[..., None], current[..., None], after)  # delivered particles stay
        self.predicted = after
        cells = after.transpose(1, 2)  # (B, A, P)
        return (cells[:, :, None, :] == self.history[:, None, :, :]).all(-1).any(-1)  # (B, A, T, P) -> (B, A)

    def restrict(self, env, after: torch.Tensor, allowed: torch.Tensor | None) -> torch.Tensor:
        """(B, A) bool: the `allowed` actions (all when None) that lead to a new state, or all of `allowed` where
        none of them does; `after` as for `revisits`."""
        if allowed is None:
            allowed = torch.ones(env.num_envs, len(env.moves), dtype=torch.bool, device=env.device)
        fresh = allowed & ~self.revisits(env, after)
        return torch.where(fresh.any(1, keepdim=True), fresh, allowed)
