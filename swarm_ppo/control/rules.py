"""The decision-time rules every scoring controller shares (docs/baselines.md): the one-step shield
(eval.shield) intersected with the revisit guard (eval.avoid_revisits), and the stack hand-off
(eval.stack_descend, ppo.stack_descend) and the field's tracking that keeps a handed-off swarm under drift
(eval.hold_hand_off). Each is a function of the env's current state, batched over
environments; the controllers and the trainer apply them, nothing else restates them."""

from __future__ import annotations

import torch

from swarm_ppo.control.revisits import RevisitGuard
from swarm_ppo.control.shield import safe_given


def successors_flat(env, positions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, K, A) flat voxels of the particles `positions` (B, K, 3) after each action, by the env's own rule, and
    (B, K, A) bool whether each of those moves collides."""
    dest, hit = env.successors(positions[:, :, None, :], env.map_index, env.moves)  # (B, K, A, 3), (B, K, A)
    return (dest * env.strides).sum(-1), hit


def allowed_actions(env, shield: bool, guard: RevisitGuard | None, after: torch.Tensor | None = None,
             hit: torch.Tensor | None = None) -> torch.Tensor | None:
    """(B, A) bool: the actions the decision-time rules leave, the shield's safe ones (eval.shield) and of those the
    ones to a new state (eval.avoid_revisits), or None when neither rule is on. `after`, `hit` (B, P, A): the
    particles' successors by `successors_flat`, where the controller has them already; both rules read the same ones."""
    if not shield and guard is None:
        return None
    if after is None:
        after, hit = successors_flat(env, env.positions)
    allowed = safe_given(hit, env.delivered) if shield else None
    return allowed if guard is None else guard.restrict(env, after, allowed)


def stack_descent(env, allowed: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
    """(B,) bool whether the undelivered particles stand on one voxel, and (B,) the action that descends the env's
    cost-to-go field (`env.cost_flat`, what the ego views show) from there: the lowest Bellman value, its collisions
    (env.potential_collision_cost each) plus the cost after the move, among the `allowed` (B, A) actions (None: all;
    ties: lowest action index). A stack moves as one particle, and for one particle this descent is an optimal path."""
    stacked, voxel = env.stack()  # (B,), (B, 3)
    dest, hit = env.successors(voxel[:, None, :], env.map_index, env.moves)  # (B, A, 3), (B, A)
    value = env.cost_at(dest) + env.cfg.potential_collision_cost * hit
    if allowed is not None:
        value = value.masked_fill(~allowed, torch.inf)
    return stacked, value.argmin(1)


def track_descent(env) -> torch.Tensor:
    """(B,) the action that descends the env's cost-to-go field (`env.cost_flat`) for the undelivered particle nearest
    to delivery in it: the lowest Bellman value for that particle (its collisions at env.potential_collision_cost plus
    the cost after the move), ties broken by the lowest summed value of the other undelivered particles, then by the
    lowest action index. On a stack every particle has the same values, so this is `stack_descent`'s unshielded
    action; where a drift has split the stack it delivers one particle at a time (StaticShortestPath's idea,
    docs/baselines.md), which never stalls where the particles pull apart. It takes no shield: the tracked particle
    often has to pass where another is pinned at a wall (nav_scale.pt at Brownian 0.1 on 20^3 vessels, 3 particles,
    delivers 0.60 of the swarm with the shield kept in the tracking, 1.00 without; docs/baselines.md)."""
    dest, hit = env.successors(env.positions[:, :, None, :], env.map_index, env.moves)  # (B, P, A, 3), (B, P, A)
    value = env.cost_at(dest) + env.cfg.potential_collision_cost * hit  # (B, P, A)
    active = ~env.delivered  # (B, P)
    nearest = torch.where(active, env.cost_at(env.positions), torch.inf).argmin(1)  # (B,) ties: lowest index
    rows = torch.arange(len(nearest), device=nearest.device)
    own = value[rows, nearest]  # (B, A)
    others_mask = active.clone()
    others_mask[rows, nearest] = False
    others = torch.where(others_mask[..., None], value, 0).sum(1)  # (B, A)
    return torch.where(own <= own.amin(1, keepdim=True), others, torch.inf).argmin(1)
