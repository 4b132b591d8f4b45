"""Drift (ours, issue 44; docs/drift.md): what moves the particles besides the uniform control input.

The paper's world moves a particle only when the field commands it. The application's does not: blood flow carries
nano-carriers, Brownian motion jitters them, and the field itself is applied with error. Three perturbations, each
its own key and off by default (then `SwarmEnv.step` never reaches this module, and every number is the paper's):

1. actuation error (`env.actuation_error`): with that probability per env and step, the move applied is another
   action than the one commanded, drawn uniformly from the other A - 1; one field, so the whole swarm takes it.
   It replaces the action before the control move, and its collisions count as control collisions c(s).
2. flow (`env.flow_strength`): after the control move, each undelivered particle is carried one voxel along its
   voxel's flow direction with its voxel's carry probability (`planning/flow.py`: a Darcy flow through the free
   voxels of each map from its inlet to its outlet, `env.flow_inlet`; faster in narrow channels).
3. Brownian motion (`env.brownian`): then, with that probability, each undelivered particle steps to one of its
   26 neighbours, uniformly.

Walls are impermeable to perturbations: a perturbation that would put a particle on an obstacle voxel or off the
map is refused, and the particle stays (counted in `StepInfo.drift_refused`, never as a collision c(s), which
counts the control move alone). A perturbation onto the target delivers the particle, and delivered particles
stay delivered. Every draw is a counter-based hash (`core/draws.py`) of (env seed, stream, episode, step in the
episode, particle), so every controller meets the same perturbations on the same episode and `env/reference.py`
replays an episode bit for bit.

Domain randomisation (`env.drift_randomise`): each episode draws its own intensities, one hash of (env seed,
stream, episode) per kind, a uniform u in [0, 1): Brownian u * env.brownian, actuation error u * env.actuation_error,
and the flow's carry probabilities u times the map's at env.flow_strength (the same field, weaker or stronger).
A policy trained so meets every intensity up to the configured ones; the ego views' flow (env.ego_flow) stays the
map's at env.flow_strength, its direction and relative speed, as the Brownian level stays unseen.
"""

from __future__ import annotations

import torch

from swarm_ppo.core.config import EnvConfig
from swarm_ppo.core.draws import below, extend, key, uniform
from swarm_ppo.planning.flow import NEIGHBOURS, carry_tables, darcy_pressure, flow_ends, velocity

# the hash's first counter: one stream per kind of draw, so no two draws share a key
SLIP, SLIP_ACTION, CARRY, KICK, KICK_DIRECTION = 1, 2, 3, 4, 5
SLIP_LEVEL, FLOW_LEVEL, KICK_LEVEL = 6, 7, 8  # env.drift_randomise: one draw per episode and kind


def drifts(cfg: EnvConfig) -> bool:
    """Whether any perturbation is on."""
    return bool(cfg.actuation_error or cfg.flow_strength or cfg.brownian)


class Perturbations:
    """The perturbations of one env: its flow tables (one row per map) and its draws."""

    def __init__(self, cfg: EnvConfig, obstacles: torch.Tensor, seed: int):
        """`obstacles` (N, X, Y, Z) bool: every map of the env's data set."""
        self.actuation_error, self.brownian = cfg.actuation_error, cfg.brownian
        self.randomise = cfg.drift_randomise
        # each stream's key of (seed, stream), hashed once: every step's draws extend it by (episode, step, particle)
        self.streams = {s: key(seed, s).to(obstacles.device)
                        for s in (SLIP, SLIP_ACTION, CARRY, KICK, KICK_DIRECTION, SLIP_LEVEL, FLOW_LEVEL, KICK_LEVEL)}
        self.neighbours = NEIGHBOURS.to(obstacles.device)  # (26, 3)
        self.obstacles_flat = obstacles.reshape(-1)
        self.voxels = int(obstacles[0].numel())
        self.upper = torch.tensor(obstacles.shape[1:], device=obstacles.device) - 1  # (3,) the largest coordinate
        self.strides = torch.tensor([obstacles.shape[2] * obstacles.shape[3], obstacles.shape[3], 1],
                                    device=obstacles.device)
        self.flow = bool(cfg.flow_strength)
        if self.flow:
            inlet, outlet = flow_ends(obstacles, cfg.flow_inlet)
            self.velocity = velocity(darcy_pressure(obstacles, inlet, outlet), obstacles)  # (N, X, Y, Z, 3)
            # (N, X*Y*Z) each: the neighbour a voxel's flow carries to, and the probability it does per step
            self.carry_direction, self.carry_probability = carry_tables(self.velocity, obstacles, cfg.flow_strength)

    def level(self, stream: int, episode: torch.Tensor) -> torch.Tensor | float:
        """The factor (B,) float64 in [0, 1) each episode scales its intensities of one kind by under
        env.drift_randomise; 1 without it."""
        return uniform(extend(self.streams[stream], episode)) if self.randomise else 1.0

    def expected_carry(self) -> torch.Tensor:
        """(N, X*Y*Z, 3) float32: each voxel's expected flow displacement per step, the carry probability times the
        neighbour it carries to (what env.ego_flow shows the ego views)."""
        shift = self.neighbours[self.carry_direction.clamp(min=0)].float()  # (N, V, 3)
        return self.carry_probability[..., None] * shift

    def applied(self, actions: torch.Tensor, episode: torch.Tensor, step: torch.Tensor,
                num_actions: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The actions (B,) the field applies for the commanded `actions` (B,), and (B,) bool where they slipped."""
        if not self.actuation_error:
            return actions, torch.zeros_like(actions, dtype=torch.bool)
        slipped = uniform(extend(self.streams[SLIP], episode, step)) < self.actuation_error * self.level(
            SLIP_LEVEL, episode)
        other = below(extend(self.streams[SLIP_ACTION], episode, step), num_actions - 1)  # one of the A - 1 others
        other = other + (other >= actions)
        return torch.where(slipped, other, actions), slipped

    def drift(self, positions: torch.Tensor, delivered: torch.Tensor, map_index: torch.Tensor, episode: torch.Tensor,
              step: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Particles at `positions` (B, P, 3) on the maps `map_index` (B,) after the flow and the Brownian steps of
        step `step` (B,) of the episodes `episode` (B,); `delivered` (B, P) are static, `target` (B, 3) delivers.
        Returns the positions, the delivered after the drift, and per env the perturbation moves made and refused."""
        b, p = positions.shape[:2]
        particle = torch.arange(p, device=positions.device)
        counters = (episode[:, None], step[:, None], particle[None])  # (B, 1), (B, 1), (1, P)
        moved = torch.zeros(b, device=positions.device)
        refused = torch.zeros(b, device=positions.device)
        if self.flow:
            flat = (positions * self.strides).sum(-1)  # (B, P)
            rows = map_index[:, None].expand(b, p)
            chance = self.carry_probability[rows, flat]  # (B, P)
            if self.randomise:
                chance = self.level(FLOW_LEVEL, episode)[:, None] * chance.double()
            carried = ~delivered & (uniform(extend(self.streams[CARRY], *counters)) < chance)
            shift = self.neighbours[self.carry_direction[rows, flat].clamp(min=0)]  # (B, P, 3)
            positions, delivered, made, blocked = self._try(positions, delivered, carried, shift, map_index, target)
            moved, refused = moved + made, refused + blocked
        if self.brownian:
            brownian = self.brownian * self.level(KICK_LEVEL, episode)
            if self.randomise:
                brownian = brownian[:, None]
            kicked = ~delivered & (uniform(extend(self.streams[KICK], *counters)) < brownian)
            shift = self.neighbours[below(extend(self.streams[KICK_DIRECTION], *counters), len(self.neighbours))]
            positions, delivered, made, blocked = self._try(positions, delivered, kicked, shift, map_index, target)
            moved, refused = moved + made, refused + blocked
        return positions, delivered, moved, refused

    def _try(self, positions, delivered, go, shift, map_index, target):
        """Move the particles `go` (B, P) by `shift` (B, P, 3) where the destination is on the map and free."""
        dest = positions + shift
        inside = ((dest >= 0) & (dest <= self.upper)).all(-1)  # (B, P)
        on_map = torch.minimum(dest.clamp(min=0), self.upper)  # where to look; `inside` rules out the rest
        ok = inside & ~self.obstacles_flat[map_index[:, None] * self.voxels + (on_map * self.strides).sum(-1)]
        made, blocked = go & ok, go & ~ok
        positions = torch.where(made[..., None], dest, positions)
        delivered = delivered | (made & positions.eq(target[:, None]).all(-1))
        return positions, delivered, made.sum(1).float(), blocked.sum(1).float()
