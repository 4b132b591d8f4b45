"""Per-map cost-to-go field of one particle: D(v) = min over action sequences of steps + w * collisions to t
(the paper's corner, or any target voxel).

The shaping term and the ego observation of our navigation recipe (`env.reward_potential`, `env.obs=ego`,
docs/paper.md) read this field. It is a map property, computed once per map with the env's own movement
rule (`moves.move_particles`: per-axis clamping, `pass` / `block` obstacles; t absorbing), by a batched
wavefront over all maps at once: Bellman relaxation
    D(v) <- min_a [ 1 + w * hit(v, a) + D(next(v, a)) ],  D(t) = 0,
to its fixed point. With every move costing at least 1 the fixed point is reached in at most V sweeps and in
practice in about the longest optimal path's number of moves.
"""

from __future__ import annotations

import torch

from swarm_ppo.core.moves import move_particles


def transitions(obstacles: torch.Tensor, moves: torch.Tensor, mode: str,
                targets: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """One particle under each action on each map, by the env's movement rule (`moves.move_particles`).

    obstacles: (N, X, Y, Z) bool; moves: (A, 3) int64; targets: (N,) flat voxel of each map's target, None for
    the paper's t = (n-1, m-1, l-1) (flat index V-1). Returns next (N, V, A) int64 flat voxels and hit (N, V, A)
    bool collisions. The target is absorbing and free of collisions.
    """
    n, size = obstacles.shape[0], obstacles.shape[1:]
    dev = obstacles.device
    voxels = size.numel()
    upper = torch.tensor(size, device=dev) - 1
    strides = torch.tensor([size[1] * size[2], size[2], 1], device=dev)
    coords = torch.cartesian_prod(*(torch.arange(s, device=dev) for s in size))  # (V, 3) in flat order
    flat_obstacles = obstacles.reshape(n, voxels)
    dest, hit = move_particles(coords[None, :, None, :], moves, upper,
                               lambda q: flat_obstacles[:, (q[0] * strides).sum(-1)], mode)  # (N, V, A, 3), (N, V, A)
    nxt = (dest * strides).sum(-1).expand_as(hit)  # in pass mode dest does not depend on the map
    if targets is None:
        targets = torch.full((n,), voxels - 1, device=dev)
    absorbing = torch.arange(voxels, device=dev)[None] == targets[:, None]  # (N, V)
    nxt = torch.where(absorbing[..., None], targets[:, None, None], nxt)
    hit = hit & ~absorbing[..., None]
    return nxt, hit


def cost_to_go(obstacles: torch.Tensor, moves: torch.Tensor, mode: str, collision_cost: float,
               targets: torch.Tensor | None = None, maps_per_chunk: int = 64) -> torch.Tensor:
    """(N, V) float32 cost-to-go D of one particle from every voxel of every map (flat index x*Y*Z + y*Z + z) to
    the map's target (`targets` (N,) flat voxels; None: the paper's corner t).

    Voxels from which the target cannot be reached (block mode, walled-in cells) get the largest finite value on
    their map plus 1 + collision_cost, so the shaping potential stays finite and such voxels still look worst."""
    dist = distances(obstacles, moves, mode, collision_cost, targets, maps_per_chunk)
    finite = torch.isfinite(dist)
    worst = torch.where(finite, dist, 0.0).amax(1, keepdim=True)
    return torch.where(finite, dist, worst + 1.0 + collision_cost)


def distances(obstacles: torch.Tensor, moves: torch.Tensor, mode: str, collision_cost: float,
              targets: torch.Tensor | None = None, maps_per_chunk: int = 64) -> torch.Tensor:
    """`cost_to_go` with inf where the target cannot be reached. Maps are relaxed `maps_per_chunk` at a time:
    the (maps, V, A) transition tables are the memory."""
    if targets is None:
        return torch.cat([_relax(chunk, moves, mode, collision_cost, None)
                          for chunk in obstacles.split(maps_per_chunk)])
    return torch.cat([_relax(chunk, moves, mode, collision_cost, goal)
                      for chunk, goal in zip(obstacles.split(maps_per_chunk), targets.split(maps_per_chunk),
                                             strict=True)])


def _relax(obstacles: torch.Tensor, moves: torch.Tensor, mode: str, collision_cost: float,
           targets: torch.Tensor | None) -> torch.Tensor:
    nxt, hit = transitions(obstacles, moves, mode, targets)
    n, voxels, actions = nxt.shape
    step_cost = 1.0 + collision_cost * hit.float()  # (N, V, A)
    dist = torch.full((n, voxels), float("inf"), device=obstacles.device)
    goal = torch.full((n,), voxels - 1, device=obstacles.device) if targets is None else targets
    dist[torch.arange(n, device=obstacles.device), goal] = 0.0
    flat_next = nxt.reshape(n, -1)
    for _ in range(voxels):
        relaxed = (step_cost + dist.gather(1, flat_next).view(n, voxels, actions)).amin(-1)
        new = torch.minimum(dist, relaxed)
        if torch.equal(new, dist):  # a host sync per sweep; the field is built once per map set
            break
        dist = new
    return dist
