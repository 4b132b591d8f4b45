"""Plain references, written for clarity, not speed, and independent of the code they check.

- `ReferenceSwarmEnv`: one environment of paper §3.2 in NumPy and Python loops (target t, or any voxel), with
  the drift of `env/perturbations.py` restated (its hash on Python ints, its rules particle by particle).
  Tests compare the batched `SwarmEnv` against it step by step; `swarm_ppo.bench env` times it as the
  per-environment loop a user would otherwise write.
- `grid_graph`: the voxel grid as a scipy sparse graph, for scipy's own Dijkstra.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix

MASK64 = (1 << 64) - 1
# the 26 neighbours of a Brownian step or a flow carry, in itertools.product order without the centre
NEIGHBOURS = [d for d in itertools.product((-1, 0, 1), repeat=3) if d != (0, 0, 0)]
SLIP, SLIP_ACTION, CARRY, KICK, KICK_DIRECTION = 1, 2, 3, 4, 5  # the hash's stream numbers


def mix64(x: int) -> int:
    """SplitMix64's output function on a Python int (Steele, Lea, Flood 2014)."""
    x = (x + 0x9E3779B97F4A7C15) & MASK64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & MASK64
    return x ^ (x >> 31)


def draw(seed: int, *counters: int) -> int:
    """The counter-based key of (seed, counters ...): SplitMix64 chained over them."""
    k = mix64(seed & MASK64)
    for c in counters:
        k = mix64(k ^ (c & MASK64))
    return k


@dataclass
class Drift:
    """What perturbs one environment's episode (docs/drift.md). `carry_direction` and `carry_probability` (X*Y*Z,):
    its map's flow tables (an index into NEIGHBOURS per voxel, and the chance of being carried there), or None."""

    seed: int
    episode: int
    actuation_error: float = 0.0
    brownian: float = 0.0
    carry_direction: np.ndarray | None = None
    carry_probability: np.ndarray | None = None


class ReferenceSwarmEnv:
    def __init__(self, obstacles: np.ndarray, path_voxels: np.ndarray, moves: np.ndarray, max_steps: int,
                 obstacle_mode: str = "pass", weights=(100.0, 20.0, -5.0, -5.0), delivered_reward="every_step",
                 target: tuple[int, int, int] | None = None, drift: Drift | None = None):
        self.obstacles = obstacles  # (X, Y, Z) bool
        self.path = {tuple(int(c) for c in v) for v in path_voxels}
        self.moves = moves
        self.max_steps = max_steps
        self.mode = obstacle_mode
        self.weights = weights
        self.delivered_reward = delivered_reward
        self.target = tuple(s - 1 for s in obstacles.shape) if target is None else tuple(int(c) for c in target)
        self.drift = drift

    def reset(self, starts: np.ndarray) -> np.ndarray:
        self.positions = [tuple(int(c) for c in p) for p in starts]
        self.delivered = [p == self.target for p in self.positions]
        self.steps = 0
        return self.observe()

    def observe(self) -> np.ndarray:
        obs = self.obstacles.astype(np.uint8)
        for p in self.positions:
            obs[p] += 2
        return obs

    def step(self, action: int):
        """One step; the last value is the reward terms a, b, c, d summed over particles. The action the field
        applied and the drift's moves made and refused this step are kept as `applied`, `drift_moves`,
        `drift_refused`."""
        drift, t = self.drift, self.steps
        applied = action
        if drift and drift.actuation_error:  # the field applies another action, uniformly among the others
            if (draw(drift.seed, SLIP, drift.episode, t) >> 11) * 2.0**-53 < drift.actuation_error:
                other = (draw(drift.seed, SLIP_ACTION, drift.episode, t) >> 1) % (len(self.moves) - 1)
                applied = other + (other >= action)
        move = self.moves[applied]
        counted = [not (d and self.delivered_reward == "once") for d in self.delivered]  # before this step
        collided = [False] * len(self.positions)
        for i, p in enumerate(self.positions):
            if self.delivered[i]:
                continue  # static
            dest = tuple(min(max(p[k] + int(move[k]), 0), self.obstacles.shape[k] - 1) for k in range(3))
            if self.mode == "block" and self.obstacles[dest]:
                collided[i] = True  # the move is refused: the particle stays
            else:
                p = dest
                collided[i] = self.mode == "pass" and bool(self.obstacles[p])
            self.positions[i] = p
            self.delivered[i] = p == self.target
        made = refused = 0
        if drift:
            for i in range(len(self.positions)):
                for kind in ("flow", "brownian"):
                    if self.delivered[i]:
                        break  # a carry onto the target delivers: no Brownian step after it
                    p = self.positions[i]
                    u = (draw(drift.seed, CARRY if kind == "flow" else KICK, drift.episode, t, i) >> 11) * 2.0**-53
                    if kind == "flow":
                        if drift.carry_probability is None:
                            continue
                        flat = int(np.ravel_multi_index(p, self.obstacles.shape))
                        if not u < float(drift.carry_probability[flat]):
                            continue
                        offset = NEIGHBOURS[int(drift.carry_direction[flat])]
                    else:
                        if not u < drift.brownian:
                            continue
                        offset = NEIGHBOURS[(draw(drift.seed, KICK_DIRECTION, drift.episode, t, i) >> 1) % 26]
                    dest = tuple(p[k] + offset[k] for k in range(3))
                    if all(0 <= dest[k] < self.obstacles.shape[k] for k in range(3)) and not self.obstacles[dest]:
                        self.positions[i], made = dest, made + 1
                        self.delivered[i] = dest == self.target
                    else:
                        refused += 1  # walls and the border are impermeable to perturbations
        terms = np.zeros(4)  # a, b, c, d summed over the counted particles
        for i, p in enumerate(self.positions):
            if counted[i]:
                terms += (p == self.target, p in self.path, collided[i], math.dist(p, self.target))
        self.steps += 1
        reward = float(np.dot(self.weights, terms))
        terminated = all(self.delivered)
        truncated = self.steps >= self.max_steps and not terminated
        self.applied, self.drift_moves, self.drift_refused = applied, made, refused
        return self.observe(), reward, terminated, truncated, terms


def grid_graph(walkable: np.ndarray, moves: np.ndarray) -> csr_matrix:
    """Unit-cost directed graph over the voxels of a (X, Y, Z) grid: an edge u -> u + move when both
    ends are walkable and inside the map. Node ids are `np.ravel_multi_index` of the voxels."""
    shape = np.array(walkable.shape)
    coords = np.stack(np.meshgrid(*[np.arange(s) for s in shape], indexing="ij"), -1).reshape(-1, 3)
    src, dst = [], []
    for m in moves:
        dest = coords + m
        ok = (dest >= 0).all(1) & (dest < shape).all(1)
        ok[ok] &= walkable[tuple(coords[ok].T)] & walkable[tuple(dest[ok].T)]
        src.append(np.ravel_multi_index(coords[ok].T, shape))
        dst.append(np.ravel_multi_index(dest[ok].T, shape))
    src, dst = np.concatenate(src), np.concatenate(dst)
    return coo_matrix((np.ones(len(src)), (src, dst)), shape=(walkable.size, walkable.size)).tocsr()
