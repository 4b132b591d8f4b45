"""The batched swarm environment (paper §3.2): B maps stepped at once, batch dimension first.

State:  positions (B, P, 3) int64, delivered (B, P) bool, map_index (B,), steps (B,), target (B, 3) int64.
One action per environment moves every particle not yet delivered by the same unit vector, clamped
to the map per axis (the uniform control input). There is no Python loop over environments or
particles in `step`; finished environments reset onto the next map of the data set in place, and their final
state comes back in `StepInfo`. The movement rule itself lives in `moves.move_particles`, shared with the
planners; `state_dict` / `load_state_dict` hold everything `step` changes, for exact resume.

The target is the paper's corner t, one voxel for all maps (env.target=point), or drawn per episode
(env.target=random, `targets.py`). What depends on it, the path term's voxels and the cost-to-go field, lives in
tables with one row per map, built once, or with one row per environment, rebuilt when its episode starts.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import torch

from swarm_ppo.config import ConfigError, EnvConfig, max_steps, obs_channels, validate_env
from swarm_ppo.cost_to_go import cost_to_go, distances
from swarm_ppo.dataset import MapSet
from swarm_ppo.gathering import corner_push_tables
from swarm_ppo.moves import move_particles, move_set
from swarm_ppo.sections import Sections
from swarm_ppo.starts import box_cells, free_box_cells, sample_start_sets
from swarm_ppo.targets import allowed_targets, check_point, draw_targets, shortest_path_voxels, start_reach


@dataclass
class StepInfo:
    """Per-environment extras of one step, each (B,) unless noted."""

    target: torch.Tensor  # sum over particles of a(s): particles on t
    on_path: torch.Tensor  # sum of b(s): particles on the optimal path
    collisions: torch.Tensor  # sum of c(s)
    distance: torch.Tensor  # sum of d(s) = ||s - t||_2
    delivered: torch.Tensor  # particles delivered after the step (before any reset)
    done_index: torch.Tensor  # (D,) environments that finished this step and were reset
    final_obs: torch.Tensor  # (D, C, X, Y, Z) their last observation, for bootstrapping truncated ones
    final_positions: torch.Tensor  # (D, P, 3) where their particles ended
    final_delivered: torch.Tensor  # (D, P) which of them were delivered


class SwarmEnv:
    def __init__(self, cfg: EnvConfig, maps: MapSet, num_envs: int, device: str | torch.device = "cpu",
                 seed: int = 0, sections: Sections | None = None):
        validate_env(cfg, maps.size)
        if cfg.starts == "dataset" and maps.starts.shape[1] < cfg.num_particles:
            raise ConfigError(f"env.starts=dataset needs start sets of env.num_particles={cfg.num_particles} "
                              f"particles, but the maps' hold {maps.starts.shape[1]}")
        self.cfg = cfg
        self.num_envs = num_envs
        self.num_particles = cfg.num_particles
        self.device = torch.device(device)
        self.size = maps.size
        self.max_steps = max_steps(cfg, self.size)
        self.num_maps = maps.num_maps
        self.maps = maps  # kept for planners and controllers that read paths and grids on the host
        # `bench train --profile` times rendering as the section "render", wherever it is called from: inside
        # step, and per minibatch with compute.rollout_storage=state
        self.sections = sections or Sections()
        dev = self.device
        # Flat voxel index of (x, y, z) is x*strides[0] + y*strides[1] + z.
        self.strides = torch.tensor([self.size[1] * self.size[2], self.size[2], 1], device=dev)
        self.voxels = int(np.prod(self.size))
        self.obstacles = torch.from_numpy(maps.obstacles).to(dev)  # (N, X, Y, Z) bool
        self.obstacles_flat = self.obstacles.reshape(-1)
        self.obstacle_u8 = self.obstacles.to(torch.uint8)
        self.moves = torch.from_numpy(move_set(cfg.moves)).to(dev)  # (A, 3)
        self.num_actions = len(self.moves)
        self.upper = torch.tensor(self.size, device=dev) - 1  # (3,) the largest coordinate, the paper's t
        self.cells = box_cells(cfg.start_box, dev)  # (C, 3)
        reach = start_reach(maps.obstacles, cfg)  # None, or the voxels from which any target is reachable
        self.box_free = torch.from_numpy(free_box_cells(maps.obstacles, cfg.start_box, reach)).to(dev)  # (N, C)
        if int(self.box_free.sum(1).min()) < self.num_particles:
            raise ValueError(f"env.num_particles={self.num_particles} exceeds the free start cells of some map")
        self.dataset_starts = torch.from_numpy(maps.starts.astype(np.int64)).to(dev)  # (N, P', 3)
        if cfg.starts == "dataset" and reach is not None:
            starts = maps.starts[:, : self.num_particles].astype(np.int64)
            cut = (~reach[np.arange(self.num_maps)[:, None], starts[..., 0], starts[..., 1], starts[..., 2]]).any(1)
            if cut.any():
                raise ConfigError(f"env.starts=dataset: the start set of map {int(np.flatnonzero(cut)[0])} holds a "
                                  f"cell cut off from (0,0,0), from which env.target={cfg.target} cannot be reached "
                                  "(env.obstacles=block); generate the maps with this env config")
        self.generator = torch.Generator(dev).manual_seed(seed)
        self.seed = seed
        self.needs_cost = cfg.obs == "ego" or bool(cfg.reward_potential)
        self._place_target(cfg, maps, num_envs)
        self._ones = torch.ones(self.num_particles, dtype=torch.uint8, device=dev)
        self._twos = 2 * self._ones
        self.obs_channels = obs_channels(cfg)
        self.obs_shape = (self.obs_channels, *self.size)
        self.obs_dtype = torch.uint8
        if self.needs_cost and not self.per_episode:
            # (N*X*Y*Z,) single-particle cost-to-go, the shaping potential and what the ego views show
            fixed = None if cfg.target == "corner" else self.fixed_target_flat.expand(self.num_maps)
            self.cost_flat = cost_to_go(self.obstacles, self.moves, cfg.obstacles, cfg.potential_collision_cost,
                                        fixed).reshape(-1)
        if cfg.potential == "compaction":
            # (8 * X*Y*Z,) per corner and need, the fewest pushes into it and their first action
            # (gathering.corner_push_tables); the corners (8, 3)
            fewest, choice = (torch.from_numpy(t).to(dev) for t in corner_push_tables(move_set(cfg.moves), self.size))
            self.corners = torch.tensor(list(itertools.product(*[(0, u) for u in self.upper.tolist()])), device=dev)
            self.corner_sign = torch.where(self.corners > 0, 1, -1)  # (8, 3): +1 where the corner is on the upper side
            self.push_fewest = fewest.reshape(-1)
            # the push's move in the corner's frame (0 once done) and the flat index of the need it leaves
            sign = self.corner_sign.view(8, 1, 1, 1, 3)
            step = torch.where((choice >= 0)[..., None], sign * self.moves[choice.clamp(min=0)], 0)  # (8, X, Y, Z, 3)
            need = torch.stack(torch.meshgrid(*[torch.arange(n, device=dev) for n in self.size], indexing="ij"), -1)
            rest = (need - step).clamp(min=0)  # (8, X, Y, Z, 3)
            self.push_step = step.reshape(-1, 3)
            self.push_next = (torch.arange(8, device=dev).view(8, 1, 1, 1) * self.voxels
                              + (rest * self.strides).sum(-1)).reshape(-1)
        if cfg.obs == "ego":
            k = 2 * cfg.ego_radius + 1
            self.obs_shape = (self.num_particles, self.obs_channels, k, k, k)
            self.obs_dtype = torch.float32
            self.view_centre, self.view_offsets = self._view_index(cfg.ego_radius)
            # env.ego_position and env.ego_swarm divide by it, so their channels mean the same on every map size
            self.position_scale = (torch.tensor(self.size, device=dev) - 1).clamp(min=1).float()
            # one row per map, or per env (filled at the episode's start)
            rows = torch.zeros(num_envs, dtype=torch.long, device=dev) if self.per_episode else \
                torch.arange(self.num_maps, device=dev)
            self.view_table = self._view_table(self.obstacles[rows], self.cost_flat.view(len(rows), -1))
            self.view_voxels = len(self.view_table) // len(rows)  # table entries per padded map

        b, p = num_envs, self.num_particles
        self.positions = torch.zeros(b, p, 3, dtype=torch.long, device=dev)
        self.delivered = torch.zeros(b, p, dtype=torch.bool, device=dev)
        self.map_index = torch.zeros(b, dtype=torch.long, device=dev)
        self.steps = torch.zeros(b, dtype=torch.long, device=dev)
        self.episode_id = torch.zeros(b, dtype=torch.long, device=dev)  # running number of each env's episode
        self.episodes_started = 0
        self.next_map = 0  # data-set cursor: finished environments take the next maps in order

    def _place_target(self, cfg: EnvConfig, maps: MapSet, num_envs: int) -> None:
        """The target (B, 3) of each env and the tables that depend on it. corner: the data set's optimal paths
        (the paper); point: shortest-path voxels per map; random: per-env rows, filled when an episode starts."""
        dev = self.device
        self.per_episode = cfg.target == "random"
        fixed = self.upper if cfg.target != "point" else torch.tensor(cfg.target_point, device=dev)
        self.target = fixed.expand(num_envs, 3).clone()  # (B, 3)
        self.fixed_target_flat = (fixed * self.strides).sum()
        if cfg.target == "corner":
            self.on_path = torch.from_numpy(maps.path_mask()).to(dev)  # (N, X, Y, Z) bool
        else:
            # fewest moves from each voxel to (0,0,0) through free voxels: one end of every path b(s) counts on
            self.origin_distance = distances(self.obstacles, self.moves, "block", 0.0,
                                             torch.zeros(self.num_maps, dtype=torch.long, device=dev))
        if cfg.target == "point":
            check_point(self.obstacles, cfg)
            self.on_path = shortest_path_voxels(self.obstacles, self.moves, self.origin_distance,
                                                self.fixed_target_flat.expand(self.num_maps)).view(self.obstacles.shape)
        if self.per_episode:
            self.allowed_targets = allowed_targets(self.obstacles, cfg, self.cells)  # (N, V)
            self.on_path = torch.zeros(num_envs, *self.size, dtype=torch.bool, device=dev)
            if self.needs_cost:
                self.cost_flat = torch.zeros(num_envs * self.voxels, device=dev)
        self.path_flat = self.on_path.reshape(-1)

    def table_rows(self, map_index: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """(B,) rows of the target's tables for states on the maps `map_index` (B,): the maps themselves, or with
        a per-episode target the environments `rows` whose episodes the states belong to (default: all, in
        order)."""
        if not self.per_episode:
            return map_index
        if rows is None:
            if len(map_index) != self.num_envs:
                raise ValueError(f"with env.target=random a state belongs to an episode's target: pass rows= for "
                                 f"{len(map_index)} states of {self.num_envs} envs")
            rows = torch.arange(self.num_envs, device=self.device)
        return rows

    # ---------------------------------------------------------------- state <-> observation
    def _lookup(self, table: torch.Tensor, positions: torch.Tensor, map_index: torch.Tensor) -> torch.Tensor:
        """(B, ...) values of a flat (N*X*Y*Z,) per-map table at the voxels `positions` (B, ..., 3) of the maps
        `map_index` (B,)."""
        batch_map = map_index.view(-1, *[1] * (positions.dim() - 2))
        flat = batch_map * self.voxels + (positions * self.strides).sum(-1)
        return table.index_select(0, flat.reshape(-1)).view(flat.shape)

    @staticmethod
    def _active_box(positions: torch.Tensor, active: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 3) lowest and highest coordinates of the `active` (B, P) particles at `positions` (B, P, 3); with
        nobody active, low is the dtype's maximum and high -1."""
        low = torch.where(active[..., None], positions, torch.iinfo(positions.dtype).max).amin(1)
        high = torch.where(active[..., None], positions, -1).amax(1)
        return low, high

    def stack(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(B,) bool whether the undelivered particles all stand on one voxel (false with nobody left), and (B, 3) that
        voxel where they do, (0, 0, 0) elsewhere."""
        low, high = self._active_box(self.positions, ~self.delivered)
        stacked = (low == high).all(1)
        return stacked, torch.where(stacked[:, None], low, 0)

    def cost_at(self, positions: torch.Tensor, map_index: torch.Tensor | None = None) -> torch.Tensor:
        """(B, ...) the single-particle cost-to-go D of each env's map and target (what the ego views show, the shaping
        potential's field) at `positions` (B, ..., 3); it exists with env.obs=ego or a shaping potential.
        `map_index` (B,): the maps the envs were on (default: the current ones; after an auto-reset the episode
        that just ended was on the one before)."""
        return self._lookup(self.cost_flat, positions, self.table_rows(self.map_index if map_index is None
                                                                       else map_index))

    def potential(self, positions: torch.Tensor, active: torch.Tensor, map_index: torch.Tensor) -> torch.Tensor:
        """(B,) the shaping potential Phi of particles at `positions` (B, P, 3), `active` (B, P) the undelivered ones,
        on the maps `map_index` (B,) (with env.target=random: the envs' own states, in order).
        sum: -sum_p D(p) (delivered particles stand on the target, D = 0).
        compaction: minus the cost of corner compaction's plan from here (`EnvConfig.potential`,
        `_compaction_costs`), the cheapest of its eight corners, or k D(p) for k particles already stacked on p."""
        rows = self.table_rows(map_index)
        cost = self._lookup(self.cost_flat, positions, rows)  # (B, P)
        if self.cfg.potential == "sum":
            return -cost.sum(1)
        k = active.sum(1)
        low, high = self._active_box(positions, active)  # (B, 3)
        stacked = (low == high).all(1)  # also false with nobody left, whose corner plans all cost 0
        stack = torch.where(stacked, k * cost.gather(1, active.int().argmax(1, keepdim=True))[:, 0], torch.inf)
        corners = self._compaction_costs(positions, active, low, high, map_index, rows)
        return -torch.minimum(stack, corners.amin(1))

    def _compaction_costs(self, positions: torch.Tensor, active: torch.Tensor, low: torch.Tensor, high: torch.Tensor,
                          map_index: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """(B, 8) the cost of corner compaction's plan into each corner (`gathering.compaction_plan`, counted in the
        units of D, summed over particles): push the swarm into the corner with the plan's fewest pushes (its order of
        moves, `gathering._cover`), every moving particle paying a step per push and potential_collision_cost per
        collision (delivered ones and those the target absorbs stop), then D of the corner for each particle left."""
        b, p = positions.shape[:2]
        corners = len(self.corners)
        anyone = active.any(1)[:, None]
        low, high = torch.where(anyone, low, 0), torch.where(anyone, high, 0)  # nobody left: nothing to push
        # Work in each corner's frame, y = s x + (s < 0) upper: every push moves y up, so a particle's y after j
        # pushes is min(y_0 + (the first j pushes' sum), upper) in closed form, and only the pushes need a loop.
        sign = self.corner_sign  # (8, 3)
        shift = (sign < 0) * self.upper
        need = self.upper - (sign * torch.where(sign > 0, low[:, None], high[:, None]) + shift)  # (B, 8, 3)
        at = (torch.arange(corners, device=self.device)[None] * self.voxels + (need * self.strides).sum(-1)).view(-1)
        length = self.push_fewest.index_select(0, at).view(b, corners)
        pushed = [torch.zeros(b, corners, 3, dtype=torch.long, device=self.device)]  # the pushes' running sums
        for _ in range(int(length.max()) if b else 0):
            pushed.append(pushed[-1] + self.push_step.index_select(0, at).view(b, corners, 3))
            at = self.push_next.index_select(0, at)
        pushed = torch.stack(pushed[1:] or pushed, 2)  # (B, 8, L, 3)
        # int32 from here: the (B, 8, P, L, 3) paths are the largest tensors of a step
        frame = (sign[:, None] * positions[:, None] + shift[:, None]).int()  # (B, 8, P, 3)
        path = torch.minimum(frame[:, :, :, None] + pushed[:, :, None].int(), self.upper.int())  # (B, 8, P, L, 3)
        # back to the map's flat voxel index, (B, 8, P, L)
        flat = ((path - shift[:, None, None].int()) * (sign * self.strides).int()[:, None, None]).sum(-1)
        on_target = flat == (self.target * self.strides).sum(-1).int()[:, None, None, None]
        in_push = torch.arange(path.shape[3], device=self.device) < length[..., None, None]  # (B, 8, 1, L)
        # a particle moves at push j while it is undelivered, not yet absorbed before j, and the push lasts
        before = torch.cat([torch.zeros_like(on_target[..., :1]), on_target[..., :-1]], -1).cummax(-1).values
        moves = active[:, None, :, None] & ~before & in_push
        hit = self.obstacles_flat.index_select(0, (map_index[:, None] * self.voxels + flat.view(b, -1)).view(-1))
        hit = hit.view(moves.shape)
        paid = (moves.float() * (1 + self.cfg.potential_collision_cost * hit.float())).sum((2, 3))  # (B, 8)
        left_over = (active[:, None] & ~on_target.any(-1)).sum(-1)  # (B, 8) particles the corner's D is paid for
        route = self._lookup(self.cost_flat, self.corners.expand(b, -1, -1), rows)  # (B, 8) D of each corner
        return paid + left_over * route

    def successors(self, positions: torch.Tensor, map_index: torch.Tensor,
                   shift: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Particles at `positions` (B, ..., 3) on the maps `map_index` (B,) after `shift` (broadcastable), under
        this env's movement rule. Returns next positions (B, ..., 3) and hit (B, ...) collisions."""
        return move_particles(positions, shift, self.upper,
                              lambda q: self._lookup(self.obstacles_flat, q, map_index), self.cfg.obstacles)

    def observe(self, positions: torch.Tensor, map_index: torch.Tensor,
                rows: torch.Tensor | None = None) -> torch.Tensor:
        """(B, C, X, Y, Z) uint8 observation of the given state; with env.target=random, `rows` (B,) names the
        environments whose episodes (and targets) the states belong to (default: all envs, in order).

        paper: one channel, obstacle voxels 1 plus 2 per particle in the voxel (§3.2).
        channels: obstacles, particle counts, optimal-path voxels as separate channels.
        A target other than the paper's corner adds a channel: 1 on the target voxel.
        ego: (B, P, C, k, k, k) float32 views (C = obs_channels), see `_ego_views`.
        """
        with self.sections("render"):
            return self._render(positions, map_index, self.table_rows(map_index, rows))

    def _render(self, positions: torch.Tensor, map_index: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        if self.cfg.obs == "ego":
            return self._ego_views(positions, rows)
        b, p = positions.shape[:2]
        cell = (positions * self.strides).sum(-1)  # (B, P) voxel index within the map
        # index_select copies whole maps; it is many times faster than advanced indexing here.
        obstacles = self.obstacle_u8.index_select(0, map_index)  # (B, X, Y, Z), a fresh copy
        if self.cfg.obs == "paper":
            obstacles.view(b, -1).scatter_add_(1, cell, self._twos.expand(b, p))
            grids = [obstacles]
        else:
            counts = torch.zeros_like(obstacles)
            counts.view(b, -1).scatter_add_(1, cell, self._ones.expand(b, p))
            grids = [obstacles, counts, self.on_path.index_select(0, rows).to(torch.uint8)]
        if self.cfg.target != "corner":
            marked = torch.zeros_like(obstacles)
            target = self.target[rows] if self.per_episode else self.target[:1].expand(b, 3)
            marked.view(b, -1).scatter_(1, (target * self.strides).sum(-1, keepdim=True), 1)
            grids.append(marked)
        return torch.stack(grids, dim=1)

    def _ego_views(self, positions: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """(B, P, C, k, k, k) float32: each particle's view of the box of radius r around it (ours).

        Channels: obstacle; outside the map (a move there is clamped); the cost-to-go step D(q) - D(p) from the
        particle's voxel p, clipped to [-3, 3] (0 outside); active (not yet delivered), constant over the view;
        the particle's own D(p) / max_steps, constant over the view; with env.ego_others, the other undelivered
        particles on each voxel; with env.ego_position, the particle's x, y, z divided by (size - 1) on that axis,
        three channels constant over the view; with env.ego_swarm, seven more constant ones (`_swarm_extent`).
        Delivered particles sit on t with D = 0.
        env.ego_field=false zeroes the two cost-to-go channels. rows (B,): the view table's rows (`table_rows`)."""
        b, p = positions.shape[:2]
        k = 2 * self.cfg.ego_radius + 1
        centre = rows[:, None] * self.view_voxels + (positions * self.view_centre).sum(-1)  # (B, P)
        seen = self.view_table[centre[..., None] + self.view_offsets]  # (B, P, k^3, 3): obstacle, outside, D
        obstacle, outside, cost = seen.unbind(-1)
        own = cost[..., k**3 // 2]  # (B, P) D(p), the view's centre
        step = torch.where(outside > 0, 0.0, (cost - own[..., None]).clamp(-3.0, 3.0))
        if not self.cfg.ego_field:  # the ablation: obstacles and the map border only
            own, step = torch.zeros_like(own), torch.zeros_like(step)
        target = self.target[rows] if self.per_episode else self.target[:1].expand(b, 3)
        active = ~positions.eq(target[:, None]).all(-1)  # (B, P)
        channels = [obstacle, outside, step, active[..., None].float().expand_as(step),
                     (own / self.max_steps)[..., None].expand_as(step)]
        if self.cfg.ego_others:
            channels.append(self._others_in_view(positions, active))
        if self.cfg.ego_position:
            where = positions / self.position_scale  # (B, P, 3) in [0, 1] on every map size
            channels += [axis[..., None].expand_as(step) for axis in where.unbind(-1)]
        if self.cfg.ego_swarm:
            channels += [value[..., None].expand_as(step) for value in self._swarm_extent(positions, active).unbind(-1)]
        return torch.stack(channels, dim=2).view(b, p, len(channels), k, k, k)  # (B, P, C, k, k, k)

    def _swarm_extent(self, positions: torch.Tensor, active: torch.Tensor) -> torch.Tensor:
        """(B, P, 7) float32 (env.ego_swarm): the undelivered particles' bounding box relative to each particle,
        (min - p) / (size - 1) and (max - p) / (size - 1) per axis, in [-1, 1], and their distinct voxels over
        their count, in (0, 1]: 1 when no two share a voxel, 1/n for one stack. A swarm with nobody left reads
        a box of zero extent at each particle and a spread of 1."""
        b, p = positions.shape[:2]
        low, high = self._active_box(positions, active)  # (B, 3)
        anyone = active.any(1)  # (B,)
        # (B, P, 3); with nobody left, each particle's own voxel: a box of zero extent
        low, high = (torch.where(anyone[:, None, None], bound[:, None], positions) for bound in (low, high))
        box = torch.cat([low - positions, high - positions], -1) / self.position_scale.repeat(2)  # (B, P, 6)
        # distinct voxels: sort each env's flat indices (-1 for the delivered) and count where the value changes
        flat = torch.where(active, (positions * self.strides).sum(-1), -1).sort(1).values  # (B, P)
        distinct = (flat[:, 1:] != flat[:, :-1]).logical_and(flat[:, 1:] >= 0).sum(1) + (flat[:, 0] >= 0)
        spread = distinct / active.sum(1).clamp(min=1)
        spread = torch.where(anyone, spread, 1.0)  # (B,)
        return torch.cat([box, spread[:, None, None].expand(b, p, 1)], -1).float()

    def _others_in_view(self, positions: torch.Tensor, active: torch.Tensor) -> torch.Tensor:
        """(B, P, k^3) float32: on each voxel of each particle's view, the undelivered particles of the same
        environment there, the particle itself left out (env.ego_others). Counted on a padded per-env grid with
        the view table's indexing, so voxels outside the map read 0."""
        b, p = positions.shape[:2]
        at = (positions * self.view_centre).sum(-1)  # (B, P); + view_offsets: flat indices in a padded map
        grid = torch.zeros(b, self.view_voxels, device=self.device)
        grid.scatter_add_(1, at + self.view_offsets[len(self.view_offsets) // 2], active.float())  # the centres
        seen = grid.gather(1, (at[..., None] + self.view_offsets).view(b, -1)).view(b, p, -1)
        seen[..., seen.shape[-1] // 2] -= active.float()  # the view's centre holds the particle itself
        return seen

    def _view_table(self, obstacles: torch.Tensor, cost: torch.Tensor) -> torch.Tensor:
        """What the ego views read: each map `obstacles` (R, X, Y, Z) with its cost-to-go `cost` (R, V), padded by
        the view radius on each side and flattened to an (R * X'Y'Z', 3) table of (obstacle, outside, D), so one
        gather renders every view without clamping. Built once per map, or per episode for a random target."""
        r = self.cfg.ego_radius
        table = torch.zeros(len(obstacles), *[s + 2 * r for s in self.size], 3, device=self.device)
        table[..., 1] = 1.0  # the padding lies outside the map
        inner = table[:, r:r + self.size[0], r:r + self.size[1], r:r + self.size[2]]
        inner[..., 0] = obstacles.float()
        inner[..., 1] = 0.0
        inner[..., 2] = cost.view(len(obstacles), *self.size)
        return table.view(-1, 3)

    def _view_index(self, radius: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The strides that take a position to its flat index in a padded map of the view table (offset by the
        padding), and the (k^3,) flat offsets of a view's voxels in flat view order."""
        padded = [s + 2 * radius for s in self.size]
        strides = torch.tensor([padded[1] * padded[2], padded[2], 1], device=self.device)
        offsets = ((box_cells(2 * radius, self.device) - radius) * strides).sum(-1)  # (k^3,)
        # a position's padded flat index is (position + radius) . strides = position . strides + radius * sum
        return strides, offsets + radius * int(strides.sum())

    # ---------------------------------------------------------------- reset
    def _start_sets(self, map_index: torch.Tensor) -> torch.Tensor:
        """(B, P, 3) start positions for the given maps (eq. 13)."""
        if self.cfg.starts == "dataset":
            return self.dataset_starts[map_index, : self.num_particles]
        chosen = sample_start_sets(self.box_free[map_index], self.num_particles, self.generator)
        return self.cells[chosen]

    def start_episodes(self, idx: torch.Tensor) -> None:
        """Move the environments `idx` (D,) onto the next maps of the data set and fresh start sets."""
        new_map = (self.next_map + torch.arange(len(idx), device=self.device)) % self.num_maps
        self.next_map = (self.next_map + len(idx)) % self.num_maps
        self.episode_id[idx] = self.episodes_started + torch.arange(len(idx), device=self.device)
        self.episodes_started += len(idx)
        self.map_index[idx] = new_map
        self.positions[idx] = self._start_sets(new_map)
        if self.per_episode:
            flat = draw_targets(self.allowed_targets[new_map], self.seed, self.episode_id[idx])
            self.target[idx] = torch.stack([flat // self.strides[0], flat // self.size[2] % self.size[1],
                                            flat % self.size[2]], -1)
            self._episode_tables(idx, new_map, flat)
        self.delivered[idx] = self.positions[idx].eq(self.target[idx, None]).all(-1)
        self.steps[idx] = 0

    def _episode_tables(self, idx: torch.Tensor, maps: torch.Tensor, flat_targets: torch.Tensor) -> None:
        """Refill the rows `idx` (D,) of the per-episode tables for targets `flat_targets` (D,) on `maps` (D,)."""
        obstacles = self.obstacles[maps]
        self.on_path[idx] = shortest_path_voxels(obstacles, self.moves, self.origin_distance[maps],
                                                 flat_targets).view(obstacles.shape)
        if self.needs_cost:
            cost = cost_to_go(obstacles, self.moves, self.cfg.obstacles, self.cfg.potential_collision_cost,
                              flat_targets)  # (D, V)
            self.cost_flat.view(self.num_envs, -1)[idx] = cost
            if self.cfg.obs == "ego":
                self.view_table.view(self.num_envs, self.view_voxels, 3)[idx] = \
                    self._view_table(obstacles, cost).view(len(idx), self.view_voxels, 3)

    def reset(self, first_episode: int = 0) -> torch.Tensor:
        """Start every environment on the maps 0..B-1; returns the first observation (B, C, X, Y, Z). Episodes are
        numbered from `first_episode` (random targets are drawn by that number: the episode on map i of a first
        pass over the maps is number i)."""
        self.next_map, self.episodes_started = 0, first_episode
        self.start_episodes(torch.arange(self.num_envs, device=self.device))
        return self.observe(self.positions, self.map_index)

    # ---------------------------------------------------------------- step
    def step(self, actions: torch.Tensor):
        """actions: (B,) int64 in [0, A). Returns obs, reward (B,), terminated (B,), truncated (B,), info."""
        move = self.moves[actions][:, None, :]  # (B, 1, 3)
        before = self.positions
        rows = self.table_rows(self.map_index)  # (B,) rows of the target's tables
        active = ~self.delivered  # (B, P) delivered particles are static
        moved, hit = self.successors(self.positions, self.map_index, move)
        new_positions = torch.where(active[..., None], moved, self.positions)
        collided = active & hit
        self.positions = new_positions
        on_target = new_positions.eq(self.target[:, None]).all(-1)  # (B, P)
        # Reward (eq. 8-12), summed over particles. every_step (the paper as written): delivered particles
        # keep collecting a(s) and b(s). once: they earn a(s) and b(s) on arrival, then nothing.
        counted = active if self.cfg.delivered_reward == "once" else torch.ones_like(active)  # (B, P)
        self.delivered = self.delivered | on_target
        self.steps = self.steps + 1

        target = (on_target & counted).sum(1).float()
        on_path = (self._lookup(self.path_flat, new_positions, rows) & counted).sum(1).float()
        collisions = collided.sum(1).float()
        distance = torch.linalg.vector_norm((new_positions - self.target[:, None]).float(), dim=-1).sum(1)
        c = self.cfg
        reward = (c.reward_target * target + c.reward_path * on_path + c.reward_collision * collisions
                  + c.reward_distance * distance)
        if c.reward_potential:
            # F = w (gamma Phi(s') - Phi(s)): policy-invariant shaping (Ng et al. 1999)
            phi_before = self.potential(before, active, self.map_index)
            phi_after = self.potential(new_positions, ~self.delivered, self.map_index)
            reward = reward + c.reward_potential * (c.potential_gamma * phi_after - phi_before)

        terminated = self.delivered.all(1)
        truncated = (self.steps >= self.max_steps) & ~terminated
        done = terminated | truncated
        delivered = self.delivered.sum(1)
        obs = self.observe(new_positions, self.map_index)
        done_index = done.nonzero().squeeze(1)  # a host sync on CUDA; only finished rows are re-rendered
        # copies (advanced indexing), taken before the resets below overwrite those rows in place
        final_obs = obs[done_index]
        final_positions, final_delivered = new_positions[done_index], self.delivered[done_index]
        if len(done_index):
            self.start_episodes(done_index)
            obs[done_index] = self.observe(self.positions[done_index], self.map_index[done_index], done_index)
        info = StepInfo(target, on_path, collisions, distance, delivered, done_index, final_obs, final_positions,
                        final_delivered)
        return obs, reward, terminated, truncated, info

    # ---------------------------------------------------------------- state for exact resume
    def state_dict(self) -> dict:
        """Everything `step` and `reset` change: the particles, the targets, the episode counters, the data-set
        cursor and the start-set generator. Maps and config are not included; they come with the constructor, and
        per-episode tables are rebuilt from the targets."""
        return {"positions": self.positions.clone(), "delivered": self.delivered.clone(), "target": self.target.clone(),
                "map_index": self.map_index.clone(), "steps": self.steps.clone(), "episode_id": self.episode_id.clone(),
                "next_map": self.next_map, "episodes_started": self.episodes_started,
                "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        if state["positions"].shape != self.positions.shape:
            raise ValueError(f"env state of shape {tuple(state['positions'].shape)} (envs, particles, 3) does not fit "
                             f"this env's {tuple(self.positions.shape)}")
        dev = self.device
        self.positions, self.delivered = state["positions"].to(dev), state["delivered"].to(dev)
        self.map_index, self.steps = state["map_index"].to(dev), state["steps"].to(dev)
        self.episode_id = state["episode_id"].to(dev)
        self.next_map, self.episodes_started = int(state["next_map"]), int(state["episodes_started"])
        self.generator.set_state(state["generator"])
        if "target" in state:  # states saved before env.target existed hold the paper's corner
            self.target = state["target"].to(dev)
        elif self.cfg.target != "corner":
            raise ValueError(f"env state without targets does not fit env.target={self.cfg.target}")
        if self.per_episode:
            every = torch.arange(self.num_envs, device=dev)
            self._episode_tables(every, self.map_index, (self.target * self.strides).sum(-1))
