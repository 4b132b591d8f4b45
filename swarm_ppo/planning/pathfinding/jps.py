"""Jump-point search (`VoxelPlanner.search(..., "jps")`; Harabor & Grastien, AAAI 2011, in 3-D after Nobes et
al., SoCS 2022) for the 26 moves under the octile cost, with or without corner cutting: A* over jump points
only, where a jump along a line of free voxels costs one look-up in the tables of `jps_tables.py` instead of a
heap entry per voxel, so it settles 5-10x fewer points than A* settles voxels on the 93 M-voxel maps of
docs/maps.md ("Planner speed"). Here are the jumps along straight, planar and diagonal directions (each
checking whether it meets the goal on the way), the search over jump points (`_jps_search`), and the walk back
that fills in every voxel between them (`_trace_jps`)."""

from __future__ import annotations

import numba
import numpy as np

from swarm_ppo.planning.pathfinding.costs import _OCTILE, _heuristic
from swarm_ppo.planning.pathfinding.grid import _NEIGHBOURHOOD
from swarm_ppo.planning.pathfinding.heap import _grown, _push
from swarm_ppo.planning.pathfinding.jps_tables import _NO_DIRECTION, _jps_successors
from swarm_ppo.planning.pathfinding.search import _open_start, _settle_next


@numba.njit(cache=True, inline="always")
def _goal_on_the_way(gx, gy, gz, d, reach):
    """Where a jump along d that visits `reach` voxels meets the goal, (gx, gy, gz) away: (i, c), the goal
    being the i-th voxel w of the line (c = 13) or covered by the jump from w along d's lower component c;
    (0, 13) if it meets the goal nowhere."""
    o = _NEIGHBOURHOOD[d]
    if (not o[0] and gx) or (not o[1] and gy) or (not o[2] and gz):
        return 0, _NO_DIRECTION  # off the line, plane or octant the jump covers
    a, b, e = gx * o[0], gy * o[1], gz * o[2]  # steps along d's axes, d's signs applied
    big = np.int64(1) << 62
    i = min(a if o[0] else big, min(b if o[1] else big, e if o[2] else big))
    if not 1 <= i <= reach:
        return 0, _NO_DIRECTION
    c = ((o[0] if a > i else 0) + 1) * 9 + ((o[1] if b > i else 0) + 1) * 3 + (o[2] if e > i else 0) + 1
    return i, c


@numba.njit(cache=True, inline="always")
def _jump_straight(records, slot, deltas, node, d, t, gx, gy, gz):
    """The first jump point along straight direction d after `node` (whose move along d is legal), or -1:
    the goal, (gx, gy, gz) away, if it lies on the way, else from the table."""
    j = np.int64(records[node, slot[d]])
    if _goal_on_the_way(gx, gy, gz, d, abs(j))[0]:
        return t
    return node + j * deltas[d] if j > 0 else -1


@numba.njit(cache=True, inline="always")
def _lower_jump_head(records, slot, deltas, node, d, gx, gy, gz):
    """For a diagonal jump along d: (j, i, c, w, wx, wy, wz), its table entry j, where it meets the goal (i, c as
    in `_goal_on_the_way`), that i-th voxel w and the goal's offset from w."""
    j = np.int64(records[node, slot[d]])
    i, c = _goal_on_the_way(gx, gy, gz, d, abs(j))
    o = _NEIGHBOURHOOD[d]
    return j, i, c, node + i * deltas[d], gx - i * o[0], gy - i * o[1], gz - i * o[2]


@numba.njit(cache=True)
def _jump_planar(records, masks, slot, deltas, node, d, t, gx, gy, gz):
    """As `_jump_straight`, for a 2-D diagonal d, whose jumps also stop where a straight jump along one of
    its components does: from the table, unless the goal is met first."""
    j, i, c, w, wx, wy, wz = _lower_jump_head(records, slot, deltas, node, d, gx, gy, gz)
    if i:
        if c == _NO_DIRECTION:
            return t
        if (_jps_successors(records, masks, w, d) >> c) & 1 and \
                _jump_straight(records, slot, deltas, w, c, t, wx, wy, wz) >= 0:
            return w
    return node + j * deltas[d] if j > 0 else -1


@numba.njit(cache=True)
def _jump_diagonal(records, masks, slot, deltas, node, d, t, gx, gy, gz):
    """As `_jump_planar`, for a 3-D diagonal d, whose jumps also stop where a jump along a 2-D or straight
    component does."""
    j, i, c, w, wx, wy, wz = _lower_jump_head(records, slot, deltas, node, d, gx, gy, gz)
    if i:
        if c == _NO_DIRECTION:
            return t
        if (_jps_successors(records, masks, w, d) >> c) & 1:
            if slot[c] >= 6:
                found = _jump_planar(records, masks, slot, deltas, w, c, t, wx, wy, wz)
            else:
                found = _jump_straight(records, slot, deltas, w, c, t, wx, wy, wz)
            if found >= 0:
                return w
    return node + j * deltas[d] if j > 0 else -1


@numba.njit(cache=True)
def _jps_search(cells, records, masks, slot, stride_x, stride_y, deltas, s, t, direction_cost, ndim, axis_costs,
                mark, hf, hh, hn):
    """A* over jump points; returns (found, cost, jump points settled, hf, hh, hn). The stored parent move of
    a jump point is its arrival direction (13 for the start)."""
    closed = mark + 1
    ny = stride_x // stride_y
    tx, ty, tz = t // stride_x, (t // stride_y) % ny, t % stride_y
    h0 = _heuristic(_OCTILE, tx - s // stride_x, ty - (s // stride_y) % ny, tz - s % stride_y, 3, axis_costs)
    size = _open_start(cells, s, mark, _NO_DIRECTION, h0, hf, hh, hn)
    expanded = 0
    while True:
        node, size = _settle_next(cells, hf, hh, hn, size, closed)
        if node < 0:
            break
        expanded += 1
        if node == t:
            return True, cells[node, 0], expanded, hf, hh, hn
        gx, gy, gz = tx - node // stride_x, ty - (node // stride_y) % ny, tz - node % stride_y
        mask = _jps_successors(records, masks, node, (cells[node, 1] >> 1) & 255)
        base = cells[node, 0]
        for e in range(27):
            if not (mask >> e) & 1:
                continue
            if ndim[e] == 1:
                v = _jump_straight(records, slot, deltas, node, e, t, gx, gy, gz)
            elif ndim[e] == 2:
                v = _jump_planar(records, masks, slot, deltas, node, e, t, gx, gy, gz)
            else:
                v = _jump_diagonal(records, masks, slot, deltas, node, e, t, gx, gy, gz)
            if v < 0:
                continue
            k = (v - node) // deltas[e]
            cost = base + k * direction_cost[e]
            seen = cells[v, 1] >> 9
            if (seen == mark or seen == closed) and cost >= cells[v, 0]:
                continue
            cells[v, 0] = cost
            cells[v, 1] = (mark << 9) | (e << 1) | 1
            o = _NEIGHBOURHOOD[e]
            h = _heuristic(_OCTILE, gx - k * o[0], gy - k * o[1], gz - k * o[2], 3, axis_costs)
            if size == hf.shape[0]:
                hf, hh, hn = _grown(hf, hh, hn, size)
            size = _push(hf, hh, hn, size, cost + h, h, np.uint32(v))
    return False, -1, expanded, hf, hh, hn


@numba.njit(cache=True)
def _jps_parent(cells, deltas, direction_cost, node, closed):
    """The voxel a jump point was reached from: back along its arrival direction to the first voxel settled
    in this search whose cost plus the straight segment's equals the jump point's (the jump's origin, or
    another voxel on the same segment with that cost, which is as good a predecessor)."""
    e = (cells[node, 1] >> 1) & 255
    target, v, k = cells[node, 0], node, 0
    while True:
        v -= deltas[e]
        k += 1
        if cells[v, 1] >> 9 == closed and cells[v, 0] + k * direction_cost[e] == target:
            return v, k


@numba.njit(cache=True)
def _trace_jps(cells, deltas, direction_cost, s, t, closed, stride_x, stride_y):
    """(L, 3) int64 voxels s..t of the padded grid, unpadded, every voxel of the path."""
    length, node = 1, t
    while node != s:
        node, k = _jps_parent(cells, deltas, direction_cost, node, closed)
        length += k
    path = np.empty((length, 3), np.int64)
    i, node = length - 1, t
    while True:
        parent, k = (node, 0) if node == s else _jps_parent(cells, deltas, direction_cost, node, closed)
        step = (node - parent) // k if k else 0
        for j in range(max(k, 1)):
            v = node - j * step
            path[i, 0] = v // stride_x - 1
            path[i, 1] = (v // stride_y) % (stride_x // stride_y) - 1
            path[i, 2] = v % stride_y - 1
            i -= 1
        if node == s:
            break
        node = parent
    return path
