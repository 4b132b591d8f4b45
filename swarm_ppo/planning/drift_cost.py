"""The cost-to-go of one particle under drift (ours, issue 44): the expected steps + w * collisions to the target
when the flow carries and Brownian kicks follow every control move (env/perturbations.py, docs/drift.md).

`cost_to_go` is the deterministic model's field: the planner that reads it expects a particle to stay where the
move leaves it. Under drift it does not, and a path along a wall against the flow is cheaper on that field than
it is. The stochastic shortest-path values that charge moves against the expected drift are the fixed point of
    Q(x, a) = 1 + w * hit(x, a) + W(next(x, a)),
    V(x)    = (1 - e - e / (A - 1)) * min_a Q(x, a) + e / (A - 1) * sum_a Q(x, a),    V(t) = 0,
    W(y)    = E[ V(y'') ]  over the flow carry y -> y' and then the Brownian kick y' -> y'',
with W(t) = 0 (a particle the move delivers is static) and a carry onto t delivering before the kick, walls and
the border refusing a perturbation (the particle stays), as the env steps them. V is the expected cost when the
field slips (actuation error e: another of the A - 1 actions, uniformly) and the particle otherwise takes the
best action. W is what a controller needs: the expected cost of standing at y right after the control move.
Where the drift can keep a particle from the target forever (`block` mode: a channel whose flow carries every step
against the only way there) the expected cost is infinite, and value iteration would climb for ever. So a particle
may also be given up, at the price G = 4 * (the map's largest finite deterministic cost + 1 + w): V <= G, the
values are the least expected cost with that option, and the sweeps converge within about G of them. With a
route the drift cannot block (every `pass`-mode map, where a particle may cross the solid) G is never reached.
Value iteration from the deterministic field; the sweeps stop when no value moves by more than `tol` relative.
"""

from __future__ import annotations

import torch

from swarm_ppo.planning.cost_to_go import distances, transitions
from swarm_ppo.planning.flow import NEIGHBOURS


def drift_successors(obstacles: torch.Tensor, carry_direction: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Where a perturbation leaves a particle: (N, V) the flat voxel its flow carry goes to and (N, V, 26) the flat
    voxel of each Brownian kick; a move onto an obstacle or off the map is refused (the voxel itself)."""
    n, size = obstacles.shape[0], obstacles.shape[1:]
    dev = obstacles.device
    upper = torch.tensor(size, device=dev) - 1
    strides = torch.tensor([size[1] * size[2], size[2], 1], device=dev)
    coords = torch.cartesian_prod(*(torch.arange(s, device=dev) for s in size))  # (V, 3)
    flat_obstacles = obstacles.reshape(n, -1)
    here = torch.arange(coords.shape[0], device=dev)

    def landing(shift: torch.Tensor) -> torch.Tensor:  # shift (N or 1, V, K, 3) -> (N, V, K) flat voxels
        dest = coords[None, :, None] + shift
        inside = ((dest >= 0) & (dest <= upper)).all(-1)
        flat = (torch.minimum(dest.clamp(min=0), upper) * strides).sum(-1).expand(n, -1, -1)
        free = ~flat_obstacles.gather(1, flat.reshape(n, -1)).view_as(flat)
        return torch.where(inside & free, flat, here[None, :, None])

    neighbours = NEIGHBOURS.to(dev)
    kicks = landing(neighbours[None, None])  # (N, V, 26)
    carry = landing(neighbours[carry_direction][:, :, None]).squeeze(2)  # (N, V)
    return carry, kicks


def drift_cost_to_go(obstacles: torch.Tensor, moves: torch.Tensor, mode: str, collision_cost: float,
                     targets: torch.Tensor, carry_direction: torch.Tensor, carry_probability: torch.Tensor,
                     brownian: float, actuation_error: float, tol: float = 1e-6, max_sweeps: int = 100_000,
                     maps_per_chunk: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    """(V, W): (N, V) float32 each, the expected cost-to-go before a control move and right after it, on each map
    (obstacles (N, X, Y, Z) bool) to its target (`targets` (N,) flat voxels), for the flow tables of
    `carry_tables` ((N, V) each; zeros for no flow) and the Brownian and actuation-error probabilities.
    Voxels that cannot reach the target are inf, as in `distances` (no perturbation leads into or out of them).
    The sweeps run in float64 (a relative `tol` far below float32's rounding) on `maps_per_chunk` maps at a time: one,
    by default, since the slowest map of a chunk sets its sweeps (35 to 370 on 20³ vessels)."""
    chunks = [_solve(*parts, moves, mode, collision_cost, brownian, actuation_error, tol, max_sweeps)
              for parts in zip(obstacles.split(maps_per_chunk), targets.split(maps_per_chunk),
                               carry_direction.split(maps_per_chunk), carry_probability.split(maps_per_chunk),
                               strict=True)]
    return torch.cat([v for v, _ in chunks]).float(), torch.cat([w for _, w in chunks]).float()


def _solve(obstacles, targets, carry_direction, carry_probability, moves, mode, collision_cost, brownian,
           actuation_error, tol, max_sweeps):
    nxt, hit = transitions(obstacles, moves, mode, targets)  # (N, V, A) each
    n, voxels, actions = nxt.shape
    step_cost = 1.0 + collision_cost * hit.double()
    carry_probability = carry_probability.double()
    dist = distances(obstacles, moves, mode, collision_cost, targets).double()
    stuck = ~torch.isfinite(dist)  # (N, V): no control leads out of these voxels, and no perturbation does
    worst = torch.where(stuck, 0.0, dist).amax(1, keepdim=True) + 1.0 + collision_cost  # (N, 1)
    capped = torch.where(stuck, worst, dist)
    give_up = 4.0 * worst
    carry, kicks = drift_successors(obstacles, carry_direction)
    is_target = torch.arange(voxels, device=obstacles.device)[None] == targets[:, None]  # (N, V)
    rows = torch.arange(n, device=obstacles.device)[:, None]
    slip = actuation_error / (actions - 1)
    value = capped
    for _ in range(max_sweeps):
        after = expected_after_drift(value, carry, carry_probability, kicks, brownian, is_target, rows)
        q = step_cost + after.gather(1, nxt.view(n, -1)).view(n, voxels, actions)
        new = torch.minimum((1.0 - actuation_error - slip) * q.amin(-1) + slip * q.sum(-1), give_up)
        new = torch.where(is_target, 0.0, torch.where(stuck, capped, new))
        # a host sync per sweep: the fields are built once per map and target
        done = bool(((new - value).abs() <= tol * new.abs().clamp(min=1.0)).all())
        value = new
        if done:
            break
    else:
        raise RuntimeError(f"drift_cost_to_go: no fixed point within {max_sweeps} sweeps (tol {tol})")
    after = expected_after_drift(value, carry, carry_probability, kicks, brownian, is_target, rows)
    return value.masked_fill(stuck, torch.inf), after.masked_fill(stuck, torch.inf)


def expected_after_drift(value: torch.Tensor, carry: torch.Tensor, carry_probability: torch.Tensor,
                         kicks: torch.Tensor, brownian: float, is_target: torch.Tensor,
                         rows: torch.Tensor) -> torch.Tensor:
    """W (N, V): the expectation of `value` (N, V) after the flow carry and then the Brownian kick, for a particle
    standing at each voxel after the control move; 0 on the target (the move delivered it)."""
    n, voxels = value.shape
    kicked = (1.0 - brownian) * value + brownian * value.gather(1, kicks.view(n, -1)).view(n, voxels, -1).mean(-1)
    kicked = torch.where(is_target, 0.0, kicked)  # a carry onto the target delivers before any kick
    after = (1.0 - carry_probability) * kicked + carry_probability * kicked[rows, carry]
    return torch.where(is_target, 0.0, after)
