"""Plain references, written for clarity, not speed, and independent of the code they check.

- `ReferenceSwarmEnv`: one environment of paper §3.2 in NumPy and Python loops (target t, or any voxel).
  Tests compare the batched `SwarmEnv` against it step by step; `swarm_ppo.bench env` times it as the
  per-environment loop a user would otherwise write.
- `grid_graph`: the voxel grid as a scipy sparse graph, for scipy's own Dijkstra.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix


class ReferenceSwarmEnv:
    def __init__(self, obstacles: np.ndarray, path_voxels: np.ndarray, moves: np.ndarray, max_steps: int,
                 obstacle_mode: str = "pass", weights=(100.0, 20.0, -5.0, -5.0), delivered_reward="every_step",
                 target: tuple[int, int, int] | None = None):
        self.obstacles = obstacles  # (X, Y, Z) bool
        self.path = {tuple(int(c) for c in v) for v in path_voxels}
        self.moves = moves
        self.max_steps = max_steps
        self.mode = obstacle_mode
        self.weights = weights
        self.delivered_reward = delivered_reward
        self.target = tuple(s - 1 for s in obstacles.shape) if target is None else tuple(int(c) for c in target)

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
        move = self.moves[action]
        terms = np.zeros(4)  # a, b, c, d summed over particles
        for i, p in enumerate(self.positions):
            collided = False
            if self.delivered[i] and self.delivered_reward == "once":
                continue  # delivered on an earlier step: static and out of the reward
            if not self.delivered[i]:
                dest = tuple(min(max(p[k] + int(move[k]), 0), self.obstacles.shape[k] - 1) for k in range(3))
                if self.mode == "block" and self.obstacles[dest]:
                    collided = True  # the move is refused: the particle stays
                else:
                    p = dest
                self.positions[i] = p
            if self.mode == "pass":
                collided = bool(self.obstacles[p])
            if p == self.target:
                self.delivered[i] = True
            terms += (p == self.target, p in self.path, collided, math.dist(p, self.target))
        self.steps += 1
        reward = float(np.dot(self.weights, terms))
        terminated = all(self.delivered)
        truncated = self.steps >= self.max_steps and not terminated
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
