"""Where the swarm must go: the target voxel of each episode (env.target, ours, issue 22; docs/targets.md).

corner: the paper's t = (n-1, m-1, l-1). point: one voxel (env.target_point), the same on every map. random: a
free voxel outside the start box, drawn per episode. A random target is a function of the env's seed and the
episode's running number only (a counter-based hash, not a generator stream), so every controller evaluated on the
same maps meets the same targets, however its episodes interleave. Targets must be reachable from every start
cell: in `block` mode only the voxels connected to (0,0,0) qualify, and start cells cut off from (0,0,0) are not
drawn (`start_reach`).
"""

from __future__ import annotations

import numpy as np
import torch

from swarm_ppo.core.config import ConfigError, EnvConfig
from swarm_ppo.core.draws import below, key
from swarm_ppo.core.moves import move_set
from swarm_ppo.maps.starts import box_cells
from swarm_ppo.planning.cost_to_go import distances


def draw_targets(allowed: torch.Tensor, seed: int, episode_id: torch.Tensor) -> torch.Tensor:
    """(D,) flat voxels: for each episode, one of the `allowed` (D, V) voxels of its map, uniformly (up to a bias
    below 2^-40 for V < 2^23) by a hash of (seed, episode number)."""
    draw = below(key(seed, episode_id), allowed.sum(1))  # (D,) rank among the allowed voxels
    return torch.searchsorted(allowed.long().cumsum(1), draw[:, None], right=True)[:, 0]


def origin_reach(obstacles: torch.Tensor, moves: str) -> torch.Tensor:
    """(N, V) bool: in `block` mode, the voxels from which a particle can reach (0,0,0), on each map. The move sets
    are symmetric and a clamped move is a move of the set, so this is also the set reachable from (0,0,0)."""
    zeros = torch.zeros(obstacles.shape[0], dtype=torch.long, device=obstacles.device)
    moves_t = torch.from_numpy(move_set(moves)).to(obstacles.device)
    return torch.isfinite(distances(obstacles, moves_t, "block", 0.0, zeros)) & ~obstacles.flatten(1)


def start_reach(obstacles: np.ndarray, env: EnvConfig) -> np.ndarray | None:
    """(N, X, Y, Z) bool, the voxels start cells may take, or None for every free one: with a target other than the
    paper's corner in `block` mode, only the voxels connected to (0,0,0), from which the target is reachable."""
    if env.target == "corner" or env.obstacles != "block":
        return None
    return origin_reach(torch.from_numpy(obstacles), env.moves).view(obstacles.shape).numpy()


def usable_maps(obstacles: np.ndarray, env: EnvConfig) -> np.ndarray:
    """(N,) bool: which (N, X, Y, Z) grids the target setting can use (data set generation resamples the others):
    all for the corner; for a point, those where it is free (and in `block` mode connected to (0,0,0)); for random
    targets, those with a voxel to draw."""
    grids = torch.from_numpy(obstacles)
    if env.target == "corner":
        return np.ones(len(obstacles), dtype=bool)
    if env.target == "point":
        x, y, z = env.target_point
        usable = ~grids[:, x, y, z]
        if env.obstacles == "block":
            usable &= origin_reach(grids, env.moves).view(grids.shape)[:, x, y, z]
        return usable.numpy()
    return _allowed(grids, env, box_cells(env.start_box)).any(1).numpy()


def _allowed(obstacles: torch.Tensor, env: EnvConfig, box: torch.Tensor) -> torch.Tensor:
    n, size = obstacles.shape[0], obstacles.shape[1:]
    allowed = ~obstacles.reshape(n, -1)
    if env.obstacles == "block":
        allowed = allowed & origin_reach(obstacles, env.moves)
    in_box = torch.zeros(size, dtype=torch.bool, device=obstacles.device)
    in_box[box[:, 0], box[:, 1], box[:, 2]] = True
    return allowed & ~in_box.reshape(1, -1)


def allowed_targets(obstacles: torch.Tensor, env: EnvConfig, box: torch.Tensor) -> torch.Tensor:
    """(N, V) bool, the voxels a random target may take on each map: free, outside the start box (`box` (C, 3)
    its cells), and in `block` mode connected to (0,0,0). A map without any is refused in one line."""
    allowed = _allowed(obstacles, env, box)
    empty = (~allowed.any(1)).nonzero()
    if len(empty):
        raise ConfigError(f"env.target=random: map {int(empty[0])} has no free voxel outside the start box "
                          f"{{0..{env.start_box}}}^3{' connected to (0,0,0)' if env.obstacles == 'block' else ''}")
    return allowed


def check_point(obstacles: torch.Tensor, env: EnvConfig) -> None:
    """env.target=point: the voxel must be free on every map, and in `block` mode connected to (0,0,0)."""
    x, y, z = env.target_point
    blocked = obstacles[:, x, y, z].nonzero()
    if len(blocked):
        raise ConfigError(f"env.target_point={list(env.target_point)} is an obstacle on map {int(blocked[0])}; "
                          "a target must be free on every map")
    if env.obstacles == "block":
        flat = (x * obstacles.shape[2] + y) * obstacles.shape[3] + z
        cut = (~origin_reach(obstacles, env.moves)[:, flat]).nonzero()
        if len(cut):
            raise ConfigError(f"env.target_point={list(env.target_point)} cannot be reached from (0,0,0) on map "
                              f"{int(cut[0])} (env.obstacles=block)")


def shortest_path_voxels(obstacles: torch.Tensor, moves: torch.Tensor, origin_distance: torch.Tensor,
                         targets: torch.Tensor) -> torch.Tensor:
    """(N, V) bool: the free voxels on some shortest obstacle-free path from (0,0,0) to each map's target, the
    path term b(s) for targets other than the paper's corner (docs/paper.md). origin_distance (N, V) holds each
    voxel's fewest moves to (0,0,0) through free voxels (`distances` in block mode at no collision cost); v is on
    such a path when its distances to both ends add up to the path's length."""
    to_target = distances(obstacles, moves, "block", 0.0, targets)
    length = origin_distance.gather(1, targets[:, None])
    return (origin_distance + to_target == length) & ~obstacles.flatten(1)
