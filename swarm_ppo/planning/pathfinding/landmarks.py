"""The landmark lower bound of A* (ALT: A*, landmarks and the triangle inequality; Goldberg & Harrelson, SODA
2005), opt-in with `VoxelPlanner(..., landmarks=K)` for maps whose geometry forces long detours, where the
octile bound is far below the true cost (it barely helps on dense small clutter: docs/maps.md, "Planner
speed"). K whole-map Dijkstra searches from farthest-point landmarks (placed by
`VoxelPlanner._place_landmarks`) give exact cost fields d_k, stored here as float32 (`_store_field`,
`_farthest`), and A* uses h(v) = max(octile(v, goal), max_k |d_k(goal) - d_k(v)|) (`_landmark_bound`). The move
graph is symmetric (a move is legal both ways: the box its ends span is the same, and both ends are walkable;
the reverse move costs the same), so by the triangle inequality both terms are lower bounds."""

from __future__ import annotations

import numba
import numpy as np

LANDMARK_BYTES_PER_VOXEL = 4  # per landmark: its cost field as float32


@numba.njit(cache=True, inline="always")
def _landmark_bound(voxel_field, goal_field, margin, axis_costs):
    """max_k |d_k(goal) - d_k(voxel)| in cost units, lowered by `margin`: a lower bound on the cost from the
    voxel to the goal (the triangle inequality on a symmetric graph). Landmarks that do not reach both add
    nothing."""
    best = 0.0
    for k in range(voxel_field.shape[0]):
        a, b = voxel_field[k], goal_field[k]
        if a < np.inf and b < np.inf:
            best = max(best, abs(np.float64(a) - np.float64(b)))
    return max(np.int64(best * axis_costs[1]) - margin, 0)


@numba.njit(cache=True)
def _store_field(cells, reached, unit, fields, k):
    """Column k of `fields`: the settled costs of a whole-region search (stamp `reached`), inf elsewhere.
    Returns the largest finite cost, in cost units."""
    largest = 0
    for v in range(cells.shape[0]):
        if cells[v, 1] >> 9 == reached:
            fields[v, k] = cells[v, 0] / unit
            largest = max(largest, cells[v, 0])
        else:
            fields[v, k] = np.inf
    return largest


@numba.njit(cache=True)
def _farthest(fields, k):
    """The voxel reached from landmark 0 whose cost from the nearest of landmarks 0..k-1 is largest."""
    best, best_v = -1.0, -1
    for v in range(fields.shape[0]):
        if fields[v, 0] < np.inf:
            nearest = fields[v, 0]
            for j in range(1, k):
                nearest = min(nearest, fields[v, j])
            if nearest > best:
                best, best_v = nearest, v
    return best_v
