"""The batched swarm environment (paper §3.2): B maps stepped at once, batch dimension first.

State:  positions (B, P, 3) int64, delivered (B, P) bool, map_index (B,), steps (B,), target (B, 3) int64.
One action per environment moves every particle not yet delivered by the same unit vector, clamped
to the map per axis (the uniform control input). There is no Python loop over environments or
particles in `step`; finished environments reset onto the next map of the data set in place, and their final
state comes back in `StepInfo`. The movement rule itself lives in `core.moves.move_particles`, shared with the
planners; `state_dict` / `load_state_dict` hold everything `step` changes, for exact resume.

This module holds the state, its dynamics and the paper's reward (eq. 8-12). What a policy sees is rendered by
`env/observations.py`; the cost-to-go table and the shaping potential live in `env/shaping.py`.

The target is the paper's corner t, one voxel for all maps (env.target=point), or drawn per episode
(env.target=random, `maps/targets.py`). What depends on it, the path term's voxels and the cost-to-go field, lives
in tables with one row per map, built once, or with one row per environment, rebuilt when its episode starts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from swarm_ppo.core.config import ConfigError, EnvConfig, max_steps, obs_channels, validate_env
from swarm_ppo.core.moves import move_particles, move_set
from swarm_ppo.core.sections import Sections
from swarm_ppo.env.observations import EgoViews, grid_observation
from swarm_ppo.env.perturbations import Perturbations, drifts
from swarm_ppo.env.shaping import CostField, lookup
from swarm_ppo.maps.dataset import MapSet
from swarm_ppo.maps.starts import box_cells, free_box_cells, sample_start_sets
from swarm_ppo.maps.targets import allowed_targets, check_point, draw_targets, shortest_path_voxels, start_reach
from swarm_ppo.planning.cost_to_go import distances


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
    # drift (env/perturbations.py; zeros, and the commanded actions, while every perturbation is off)
    applied: torch.Tensor  # the action the field applied (env.actuation_error: not always the one commanded)
    slipped: torch.Tensor  # bool: the applied action differs from the commanded one
    drift_moves: torch.Tensor  # perturbation moves made (flow and Brownian steps), counted per particle
    drift_refused: torch.Tensor  # perturbation moves refused by a wall or the map's border (not collisions c(s))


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
        self.obs_channels = obs_channels(cfg)
        # what a particle adds to its voxel of a grid: 2 in the paper's one channel, 1 in the count channel
        self.particle_marks = torch.full((self.num_particles,), 2 if cfg.obs == "paper" else 1, dtype=torch.uint8,
                                         device=dev)
        self.obs_shape = (self.obs_channels, *self.size)
        self.obs_dtype = torch.uint8
        if self.needs_cost:
            # the single-particle cost-to-go D, per map (or per env, filled at each episode's start): the shaping
            # potential's field and what the ego views show
            fixed = None if cfg.target == "corner" else self.fixed_target_flat
            self.field = CostField(cfg, self.obstacles, self.moves, num_envs if self.per_episode else 0, fixed)
        # drift: None while every perturbation is off, so the paper's step never reaches it
        self.perturbations = Perturbations(cfg, self.obstacles, seed) if drifts(cfg) else None
        if cfg.obs == "ego":
            k = 2 * cfg.ego_radius + 1
            self.obs_shape = (self.num_particles, self.obs_channels, k, k, k)
            self.obs_dtype = torch.float32
            rows = torch.zeros(num_envs, dtype=torch.long, device=dev) if self.per_episode else \
                torch.arange(self.num_maps, device=dev)
            self.flow_push = None  # env.ego_flow: (N, V, 3) each voxel's expected flow carry per step
            if cfg.ego_flow:
                drift = self.perturbations
                self.flow_push = drift.expected_carry() if drift is not None and drift.flow else \
                    torch.zeros(self.num_maps, self.voxels, 3, device=dev)
            self.views = EgoViews(cfg, self.size, self.max_steps, self.obstacles[rows],
                                  self.field.flat.view(len(rows), -1),
                                  None if self.flow_push is None else self.flow_push[rows])
        self._no_drift = torch.zeros(num_envs, device=dev)  # StepInfo's drift counts while nothing drifts
        self._no_drift_flags = torch.zeros(num_envs, dtype=torch.bool, device=dev)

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

    # ---------------------------------------------------------------- reading the state
    def _lookup(self, table: torch.Tensor, positions: torch.Tensor, map_index: torch.Tensor) -> torch.Tensor:
        """(B, ...) values of a flat (N*X*Y*Z,) per-map table at the voxels `positions` (B, ..., 3) of the maps
        `map_index` (B,)."""
        return lookup(table, self.voxels, self.strides, positions, map_index)

    def stack(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(B,) bool whether the undelivered particles all stand on one voxel (false with nobody left), and (B, 3) that
        voxel where they do, (0, 0, 0) elsewhere."""
        active = ~self.delivered
        low = torch.where(active[..., None], self.positions, torch.iinfo(self.positions.dtype).max).amin(1)
        high = torch.where(active[..., None], self.positions, -1).amax(1)  # (B, 3); nobody active: max and -1
        stacked = (low == high).all(1)
        return stacked, torch.where(stacked[:, None], low, 0)

    @property
    def cost_flat(self) -> torch.Tensor:
        """(R * X*Y*Z,) the cost-to-go table D (`env/shaping.py`), one row per map or per env; it exists with
        env.obs=ego or a shaping potential."""
        return self.field.flat

    def cost_at(self, positions: torch.Tensor, map_index: torch.Tensor | None = None) -> torch.Tensor:
        """(B, ...) the single-particle cost-to-go D of each env's map and target (what the ego views show, the shaping
        potential's field) at `positions` (B, ..., 3). `map_index` (B,): the maps the envs were on (default: the
        current ones; after an auto-reset the episode that just ended was on the one before)."""
        return self.field.lookup(positions, self.table_rows(self.map_index if map_index is None else map_index))

    def potential(self, positions: torch.Tensor, map_index: torch.Tensor) -> torch.Tensor:
        """(B,) the shaping potential Phi = -sum_p D(p) of particles at `positions` (B, P, 3) on the maps `map_index`
        (B,) (with env.target=random: the envs' own states, in order)."""
        return self.field.potential(positions, self.table_rows(map_index))

    def successors(self, positions: torch.Tensor, map_index: torch.Tensor,
                   shift: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Particles at `positions` (B, ..., 3) on the maps `map_index` (B,) after `shift` (broadcastable), under
        this env's movement rule. Returns next positions (B, ..., 3) and hit (B, ...) collisions."""
        return move_particles(positions, shift, self.upper,
                              lambda q: self._lookup(self.obstacles_flat, q, map_index), self.cfg.obstacles)

    def observe(self, positions: torch.Tensor, map_index: torch.Tensor,
                rows: torch.Tensor | None = None) -> torch.Tensor:
        """The observation of the given state (`env/observations.py`): (B, C, X, Y, Z) uint8 grids, or with
        env.obs=ego (B, P, C, k, k, k) float32 views. With env.target=random, `rows` (B,) names the environments whose
        episodes (and targets) the states belong to (default: all envs, in order)."""
        rows = self.table_rows(map_index, rows)
        with self.sections("render"):
            target = None if self.cfg.target == "corner" else \
                self.target[rows] if self.per_episode else self.target[:1].expand(len(rows), 3)
            if self.cfg.obs == "ego":
                return self.views(positions, rows, self.target[:1].expand(len(rows), 3) if target is None else target)
            # index_select copies whole maps; it is many times faster than advanced indexing here
            return grid_observation(self.cfg.obs, self.obstacle_u8.index_select(0, map_index), positions, self.strides,
                                    self.particle_marks,
                                    self.on_path.index_select(0, rows) if self.cfg.obs == "channels" else None, target)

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
            cost = self.field.refill(idx, obstacles, flat_targets)  # (D, V)
            if self.cfg.obs == "ego":
                self.views.refill(idx, obstacles, cost, None if self.flow_push is None else self.flow_push[maps])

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
        applied, slipped = actions, self._no_drift_flags
        if self.perturbations is not None:  # env.actuation_error: the field may apply another action
            applied, slipped = self.perturbations.applied(actions, self.episode_id, self.steps, self.num_actions)
        move = self.moves[applied][:, None, :]  # (B, 1, 3)
        before = self.positions
        rows = self.table_rows(self.map_index)  # (B,) rows of the target's tables
        active = ~self.delivered  # (B, P) delivered particles are static
        moved, hit = self.successors(self.positions, self.map_index, move)
        new_positions = torch.where(active[..., None], moved, self.positions)
        collided = active & hit
        on_target = new_positions.eq(self.target[:, None]).all(-1)  # (B, P)
        delivered = self.delivered | on_target
        drift_moves = drift_refused = self._no_drift
        if self.perturbations is not None:  # flow, then Brownian steps, on the particles the move left undelivered
            new_positions, delivered, drift_moves, drift_refused = self.perturbations.drift(
                new_positions, delivered, self.map_index, self.episode_id, self.steps, self.target)
            on_target = new_positions.eq(self.target[:, None]).all(-1)
        self.positions = new_positions
        # Reward (eq. 8-12), summed over particles. every_step (the paper as written): delivered particles
        # keep collecting a(s) and b(s). once: they earn a(s) and b(s) on arrival, then nothing.
        counted = active if self.cfg.delivered_reward == "once" else torch.ones_like(active)  # (B, P)
        self.delivered = delivered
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
            phi_before = self.potential(before, self.map_index)
            phi_after = self.potential(new_positions, self.map_index)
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
                        final_delivered, applied, slipped, drift_moves, drift_refused)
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
