"""What a policy sees of a batched state (paper §3.2, and our ego views): pure rendering, no env state changes.

Grids, (B, C, X, Y, Z) uint8 (`grid_observation`):
  paper:    one channel, obstacle voxels 1 plus 2 per particle in the voxel (§3.2; the encoding is ours).
  channels: obstacles, particle counts and the optimal path's voxels as three channels.
  A target other than the paper's corner adds a channel: 1 on the target voxel.
Ego views, (B, P, C, k, k, k) float32 with k = 2r + 1 (`EgoViews`, ours): each particle's view of the box of
radius r around it, read from a padded per-map (or per-episode) table with one gather.
"""

from __future__ import annotations

import torch

from swarm_ppo.core.config import EnvConfig
from swarm_ppo.maps.starts import box_cells


def grid_observation(mode: str, obstacle_u8: torch.Tensor, positions: torch.Tensor, strides: torch.Tensor,
                     marks: torch.Tensor, on_path: torch.Tensor | None, target: torch.Tensor | None) -> torch.Tensor:
    """(B, C, X, Y, Z) uint8 grids of particles at `positions` (B, P, 3) on the maps `obstacle_u8` (B, X, Y, Z), a
    fresh copy this function may write into. `marks` (P,) uint8: what each particle adds to its voxel (2 in the
    paper's grid, 1 in the count channel; kept by the env, since a fresh tensor per step is measurable overhead).
    `on_path` (B, X, Y, Z) bool: the path channel (mode=channels); `target` (B, 3): the target channel, or None for
    the paper's corner."""
    b, p = positions.shape[:2]
    cell = (positions * strides).sum(-1)  # (B, P) voxel index within the map
    if mode == "paper":
        obstacle_u8.view(b, -1).scatter_add_(1, cell, marks.expand(b, p))
        grids = [obstacle_u8]
    else:
        counts = torch.zeros_like(obstacle_u8)
        counts.view(b, -1).scatter_add_(1, cell, marks.expand(b, p))
        grids = [obstacle_u8, counts, on_path.to(torch.uint8)]
    if target is not None:
        marked = torch.zeros_like(obstacle_u8)
        marked.view(b, -1).scatter_(1, (target * strides).sum(-1, keepdim=True), 1)
        grids.append(marked)
    return torch.stack(grids, dim=1)


class EgoViews:
    """The table the ego views read, and the views themselves (env.obs=ego).

    Channels of a view: obstacle; outside the map (a move there is clamped); the cost-to-go step D(q) - D(p) from the
    particle's voxel p, clipped to [-3, 3] (0 outside); active (not yet delivered), constant over the view; the
    particle's own D(p) / max_steps, constant over the view. Delivered particles sit on the target with D = 0.
    env.ego_field=false zeroes the two cost-to-go channels (the ablation: the views show only the map). With
    env.ego_flow, three more: each voxel's expected flow carry per step (the carry probability times the unit
    offset it carries to, per axis; 0 outside the map and on walls), so a policy sees what pushes it."""

    def __init__(self, cfg: EnvConfig, size: tuple[int, ...], max_steps: int, obstacles: torch.Tensor,
                 cost: torch.Tensor, flow: torch.Tensor | None = None):
        """`obstacles` (R, X, Y, Z) bool, `cost` (R, X*Y*Z) and with env.ego_flow `flow` (R, X*Y*Z, 3): one row per
        map, or per env for a per-episode target (then refilled by `refill` when an episode starts)."""
        self.radius, self.field = cfg.ego_radius, cfg.ego_field
        self.size, self.max_steps = size, max_steps
        self.device = obstacles.device
        padded = [s + 2 * self.radius for s in size]
        # a position's flat index in a padded map is (position + r) . strides = position . strides + r * sum(strides)
        self.strides = torch.tensor([padded[1] * padded[2], padded[2], 1], device=self.device)
        self.offsets = ((box_cells(2 * self.radius, self.device) - self.radius) * self.strides).sum(-1) \
            + self.radius * int(self.strides.sum())  # (k^3,) flat offsets of a view's voxels, in view order
        self.columns = 3 + 3 * (flow is not None)  # obstacle, outside, D (and the flow's three axes)
        self.table = self._table(obstacles, cost, flow)
        self.voxels = len(self.table) // len(obstacles)  # table entries per padded map

    def _table(self, obstacles: torch.Tensor, cost: torch.Tensor, flow: torch.Tensor | None) -> torch.Tensor:
        """Each map `obstacles` (R, X, Y, Z) with its cost-to-go `cost` (R, V) (and flow (R, V, 3)), padded by the view
        radius on each side and flattened to an (R * X'Y'Z', columns) table of (obstacle, outside, D[, flow]), so one
        gather renders every view without clamping."""
        r, (x, y, z) = self.radius, self.size
        table = torch.zeros(len(obstacles), x + 2 * r, y + 2 * r, z + 2 * r, self.columns, device=self.device)
        table[..., 1] = 1.0  # the padding lies outside the map
        inner = table[:, r:r + x, r:r + y, r:r + z]
        inner[..., 0] = obstacles.float()
        inner[..., 1] = 0.0
        inner[..., 2] = cost.view(len(obstacles), x, y, z)
        if flow is not None:
            inner[..., 3:] = flow.view(len(obstacles), x, y, z, 3)
        return table.view(-1, self.columns)

    def refill(self, rows: torch.Tensor, obstacles: torch.Tensor, cost: torch.Tensor,
               flow: torch.Tensor | None = None) -> None:
        """Rebuild the table rows `rows` (D,) for new per-episode fields `cost` (D, V) on `obstacles` (D, X, Y, Z)."""
        self.table.view(-1, self.voxels, self.columns)[rows] = \
            self._table(obstacles, cost, flow).view(len(rows), self.voxels, self.columns)

    def __call__(self, positions: torch.Tensor, rows: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """(B, P, C, k, k, k) float32 views of particles at `positions` (B, P, 3); `rows` (B,) their table rows,
        `target` (B, 3) their episodes' targets."""
        b, p = positions.shape[:2]
        k = 2 * self.radius + 1
        centre = rows[:, None] * self.voxels + (positions * self.strides).sum(-1)  # (B, P)
        seen = self.table[centre[..., None] + self.offsets]  # (B, P, k^3, columns)
        obstacle, outside, cost = seen[..., 0], seen[..., 1], seen[..., 2]  # (B, P, k^3) each
        own = cost[..., k**3 // 2]  # (B, P) D(p), the view's centre
        step = torch.where(outside > 0, 0.0, (cost - own[..., None]).clamp(-3.0, 3.0))
        if not self.field:
            own, step = torch.zeros_like(own), torch.zeros_like(step)
        active = ~positions.eq(target[:, None]).all(-1)  # (B, P)
        channels = [obstacle, outside, step, active[..., None].float().expand_as(step),
                    (own / self.max_steps)[..., None].expand_as(step)]
        if self.columns > 3:  # env.ego_flow
            channels += list(seen[..., 3:].unbind(-1))
        return torch.stack(channels, dim=2).view(b, p, len(channels), k, k, k)
