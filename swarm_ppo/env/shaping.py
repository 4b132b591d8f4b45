"""The cost-to-go table D and the shaping potential that reads it (our navigation recipe, docs/paper.md).

D(v) is one particle's cost-to-go from voxel v to its map's target under the env's movement rule: the fewest
steps plus env.potential_collision_cost per collision (`planning.cost_to_go`). The table has one row per map
for a target fixed per map (corner, point), or one row per env for a per-episode target (env.target=random),
refilled when the env's episode starts. The ego views show it; the shaping reward F = w (gamma Phi(s') - Phi(s))
with Phi(s) = -sum_p D(p) (Ng et al. 1999) is policy-invariant; the stack hand-off descends it.
"""

from __future__ import annotations

import torch

from swarm_ppo.core.config import EnvConfig
from swarm_ppo.planning.cost_to_go import cost_to_go


class CostField:
    """(R * X*Y*Z,) flat table of D, R rows (maps or envs); `lookup` reads it at batches of voxels."""

    def __init__(self, cfg: EnvConfig, obstacles: torch.Tensor, moves: torch.Tensor, rows: int,
                 fixed_target_flat: torch.Tensor | None):
        """`obstacles` (N, X, Y, Z) bool, every map. With `fixed_target_flat` (the flat target voxel; None: the
        paper's corner) the table holds one row per map, computed now; with `rows` > 0 and a per-episode target it
        holds `rows` zero rows that `refill` fills."""
        self.cfg, self.moves = cfg, moves
        self.voxels = int(obstacles[0].numel())
        self.strides = torch.tensor([obstacles.shape[2] * obstacles.shape[3], obstacles.shape[3], 1],
                                    device=obstacles.device)
        if rows:
            self.flat = torch.zeros(rows * self.voxels, device=obstacles.device)
        else:
            fixed = None if fixed_target_flat is None else fixed_target_flat.expand(len(obstacles))
            self.flat = cost_to_go(obstacles, moves, cfg.obstacles, cfg.potential_collision_cost, fixed).reshape(-1)

    def refill(self, rows: torch.Tensor, obstacles: torch.Tensor, flat_targets: torch.Tensor) -> torch.Tensor:
        """Recompute the rows `rows` (D,) for targets `flat_targets` (D,) on `obstacles` (D, X, Y, Z); returns the
        new (D, V) rows (the ego views copy them into their own table)."""
        cost = cost_to_go(obstacles, self.moves, self.cfg.obstacles, self.cfg.potential_collision_cost, flat_targets)
        self.flat.view(-1, self.voxels)[rows] = cost
        return cost

    def rows(self, rows: torch.Tensor) -> torch.Tensor:
        """(len(rows), V) the table's rows."""
        return self.flat.view(-1, self.voxels)[rows]

    def lookup(self, positions: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """(B, ...) D at the voxels `positions` (B, ..., 3) of the table rows `rows` (B,)."""
        return lookup(self.flat, self.voxels, self.strides, positions, rows)

    def potential(self, positions: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """(B,) Phi(s) = -sum_p D(p) of particles at `positions` (B, P, 3): delivered particles stand on the target,
        where D = 0, so they add nothing."""
        return -self.lookup(positions, rows).sum(1)


def lookup(table: torch.Tensor, voxels: int, strides: torch.Tensor, positions: torch.Tensor,
           rows: torch.Tensor) -> torch.Tensor:
    """(B, ...) values of a flat (R * voxels,) per-row table at the voxels `positions` (B, ..., 3) of the rows
    `rows` (B,)."""
    batch_row = rows.view(-1, *[1] * (positions.dim() - 2))
    flat = batch_row * voxels + (positions * strides).sum(-1)
    return table.index_select(0, flat.reshape(-1)).view(flat.shape)
