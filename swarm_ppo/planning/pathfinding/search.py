"""A* and Dijkstra on the planner's padded flat grid (paper §2): one settle loop compiled with numba
(`_search`), Dijkstra being that loop with a zero heuristic and a whole-map search (no goal) the way landmark
fields are made; the two steps it shares with jump-point search (`_open_start`, `_settle_next`); and the walk
back along the stored parent moves that turns a search into a path (`_trace`). Each voxel's record in `cells`
carries a search stamp, so a query touches only the voxels it explores and nothing is cleared between
queries."""

from __future__ import annotations

import numba
import numpy as np

from swarm_ppo.planning.pathfinding.costs import _NO_HEURISTIC, _heuristic
from swarm_ppo.planning.pathfinding.heap import _grown, _pop, _push
from swarm_ppo.planning.pathfinding.landmarks import _landmark_bound


@numba.njit(cache=True, inline="always")
def _open_start(cells, s, mark, parent, h0, hf, hh, hn):
    """Puts the start on the heap at cost 0 with parent move `parent` (stamp `mark`): the new heap size."""
    cells[s, 0] = 0
    cells[s, 1] = (mark << 9) | (parent << 1) | 1
    return _push(hf, hh, hn, 0, h0, h0, np.uint32(s))


@numba.njit(cache=True, inline="always")
def _settle_next(cells, hf, hh, hn, size, closed):
    """Pops entries until one whose voxel is not settled yet and settles it (stamp `closed`): (voxel, new
    size), voxel -1 when the heap runs out. Skipped entries are stale: their voxel was settled cheaper."""
    while size > 0:
        top, size = _pop(hf, hh, hn, size)
        node = np.int64(top)
        if cells[node, 1] >> 9 != closed:
            cells[node, 1] = (closed << 9) | (cells[node, 1] & 511)
            return node, size
    return -1, size


@numba.njit(cache=True)
def _search(cells, stride_x, stride_y, deltas, move_nb, move_cost, move_shift, box, box_len, needed, s, t,
            kind, max_step_l1, axis_costs, fields, margin, mark, hf, hh, hn):
    """One search on the padded flat grid; returns (found, cost, expanded, hf, hh, hn).

    `cells` is (N, 2) int64 per voxel: the cost so far, and (stamp << 9) | (parent move << 1) | walkable.
    One record per voxel: looking at a neighbour costs one cache miss, not one per array. Stamp `mark`
    means the cost is this search's best so far, `mark + 1` that the voxel is settled; anything lower is
    left over from earlier searches. `fields` is (N, K) float32 landmark cost fields (K = 0: none), used
    with `kind != _NO_HEURISTIC`; t < 0 searches the whole reachable region. The heap arrays come back
    possibly grown.

    A settled voxel is opened again when a cheaper path to it turns up. With the move-count and octile
    heuristics, which are consistent, that never happens; the landmark bound is admissible but, its fields
    being rounded to float32, consistent only to within about 1e-7 relative, and reopening keeps the first
    goal pop optimal with any admissible heuristic."""
    closed = mark + 1
    tx, ty, tz = t // stride_x, (t // stride_y) % (stride_x // stride_y), t % stride_y
    sx, sy, sz = s // stride_x, (s // stride_y) % (stride_x // stride_y), s % stride_y
    free = np.zeros(27, np.bool_)
    num_moves = move_nb.shape[0]
    use_landmarks = kind != _NO_HEURISTIC and fields.shape[1] > 0 and t >= 0
    goal_field = fields[t] if use_landmarks else fields[0]
    h0 = _heuristic(kind, tx - sx, ty - sy, tz - sz, max_step_l1, axis_costs)
    if use_landmarks:
        h0 = max(h0, _landmark_bound(fields[s], goal_field, margin, axis_costs))
    size = _open_start(cells, s, mark, 0, h0, hf, hh, hn)
    expanded = 0
    while True:
        node, size = _settle_next(cells, hf, hh, hn, size, closed)
        if node < 0:
            break
        expanded += 1
        if node == t:
            return True, cells[node, 0], expanded, hf, hh, hn
        x, y, z = node // stride_x, (node // stride_y) % (stride_x // stride_y), node % stride_y
        for k in range(needed.shape[0]):
            free[needed[k]] = cells[node + deltas[needed[k]], 1] & 1
        base = cells[node, 0]
        for a in range(num_moves):
            legal = True
            for j in range(box_len[a]):
                if not free[box[a, j]]:
                    legal = False
                    break
            if not legal:
                continue
            v = node + deltas[move_nb[a]]
            seen = cells[v, 1] >> 9
            cost = base + move_cost[a]
            if (seen == mark or seen == closed) and cost >= cells[v, 0]:
                continue
            cells[v, 0] = cost
            cells[v, 1] = (mark << 9) | (a << 1) | 1
            h = _heuristic(kind, tx - x - move_shift[a, 0], ty - y - move_shift[a, 1], tz - z - move_shift[a, 2],
                           max_step_l1, axis_costs)
            if use_landmarks:
                h = max(h, _landmark_bound(fields[v], goal_field, margin, axis_costs))
            if size == hf.shape[0]:
                hf, hh, hn = _grown(hf, hh, hn, size)
            size = _push(hf, hh, hn, size, cost + h, h, np.uint32(v))
    return False, -1, expanded, hf, hh, hn


@numba.njit(cache=True)
def _trace(cells, deltas, move_nb, s, t, stride_x, stride_y):
    """(L, 3) int64 voxels s..t of the padded grid, unpadded, from the parent moves."""
    length = 1
    node = t
    while node != s:
        node -= deltas[move_nb[(cells[node, 1] >> 1) & 255]]
        length += 1
    path = np.empty((length, 3), np.int64)
    node = t
    for i in range(length - 1, -1, -1):
        path[i, 0] = node // stride_x - 1
        path[i, 1] = (node // stride_y) % (stride_x // stride_y) - 1
        path[i, 2] = node % stride_y - 1
        if i:
            node -= deltas[move_nb[(cells[node, 1] >> 1) & 255]]
    return path
