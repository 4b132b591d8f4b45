"""Jump-point search's tables, built once per map: the pruning rule (which neighbours a voxel reached along
direction d keeps as successors, found by a tiny Dijkstra inside its 3x3x3 neighbourhood: `_jps_mask`), the
successor mask of every neighbourhood pattern the map has, and each voxel's jump length along each of the 26
directions (`_map_tables`: `JPS_BYTES_PER_VOXEL` bytes per voxel, built by the first 'jps' query or
`VoxelPlanner.prepare_jps()`). The rule, why it is exact and how the tables are filled are in the comment
above `_jps_tables`; the search that reads them is in `jps.py`."""

from __future__ import annotations

import numba
import numpy as np

from swarm_ppo.planning.pathfinding.costs import _AXIS_COSTS
from swarm_ppo.planning.pathfinding.grid import _NEIGHBOURHOOD

# JPS (Harabor & Grastien, AAAI 2011) for the 26 moves under the octile cost (3-D form: Nobes et al., SoCS 2022),
# with forced neighbours found by a local search instead of hand-derived rules, so that one rule serves both
# move rules. Directions are neighbourhood indices (0..26; 13 = none, the start). A voxel reached by
# direction d from p = voxel - d keeps every legal neighbour e as a successor except when e is not a
# *component* of d (each coordinate 0 or d's) and, inside the voxel's 3x3x3 neighbourhood and avoiding the
# voxel, either a path from p to voxel + e is strictly cheaper than d then e, or e contains d and the same two
# moves in canonical order (e first, then d) are legal. In a free neighbourhood exactly the components are
# kept, the natural successors of diagonal-first order (checked by tests/test_pathfinding.py).
# Why it is exact: take, among the optimal paths to the goal, one that puts the higher-dimensional of two
# consecutive moves first wherever that is legal (swapping moves the larger move earlier, so such a path
# exists); no step of it is pruned, as a cheaper detour would contradict optimality and a legal swap its
# choice. The search keeps one arrival direction per jump point (that of its first cheapest path); that this
# loses nothing when two arrivals tie is checked, not proven here: lengths against scipy's Dijkstra on random
# clutter and boxes, with and without corner cutting, and against the benchmark's published lengths.
# A jump from a voxel along d stops at the goal, at a voxel with a forced successor, or (d diagonal) at a
# voxel from which a jump along one of d's lower components stops; it dies where the move along d is
# illegal. That depends on the map only, not on the query, so `_jump_tables` stores it per voxel and
# direction and a jump is one look-up plus a check for the goal (`jps._goal_on_the_way`). Successor masks
# depend only on the neighbourhood's 27 walkable bits and d: one table row per pattern the map has.
_NO_DIRECTION = 13
_ALL_FREE = (1 << 27) - 1
_ALL_26 = {tuple(o) for o in _NEIGHBOURHOOD.tolist() if any(o)}  # the moves JPS's natural successors assume
JPS_BYTES_PER_VOXEL = 64  # one record: a jump length per direction and the neighbourhood pattern id


def _jps_tables(corner_cutting: bool):
    """Per direction: components (bit mask, and as lists of the lower ones, 2-D first), cost in cost units,
    number of coordinates it changes; per (neighbourhood voxel, move) inside the 3x3x3 cube: the voxels the
    move needs walkable (its destination first; -1 rows where the destination leaves the cube)."""
    offsets = _NEIGHBOURHOOD
    ndim = np.abs(offsets).sum(1)
    natural = np.zeros(27, np.int64)
    lower = np.full((27, 6), -1, np.int64)
    for d in range(27):
        parts = [e for e in range(27) if e != _NO_DIRECTION
                 and all(o == 0 or o == p for o, p in zip(offsets[e], offsets[d], strict=True))]
        # the start (no arrival direction) keeps every move
        natural[d] = sum(1 << e for e in parts) if d != _NO_DIRECTION else _ALL_FREE ^ (1 << _NO_DIRECTION)
        below = sorted((e for e in parts if ndim[e] < ndim[d]), key=lambda e: -ndim[e])
        lower[d, : len(below)] = below
    cube_box = np.full((27, 27, 8), -1, np.int64)
    for u in range(27):
        for m in range(27):
            dest = offsets[u] + offsets[m]
            if m == _NO_DIRECTION or np.abs(dest).max() > 1:
                continue
            spans = [[c] for c in offsets[m]] if corner_cutting else \
                [range(min(c, 0), max(c, 0) + 1) for c in offsets[m]]
            cells = [tuple(offsets[u] + (a, b, c)) for a in spans[0] for b in spans[1] for c in spans[2]
                     if (a, b, c) != (0, 0, 0)]
            cells.sort(key=lambda v: tuple(v) != tuple(dest))  # destination first
            for j, v in enumerate(cells):
                cube_box[u, m, j] = (v[0] + 1) * 9 + (v[1] + 1) * 3 + v[2] + 1
    return natural, lower, _AXIS_COSTS[ndim], ndim, cube_box


@numba.njit(cache=True, inline="always")
def _cube_move_free(pattern, cube_box, u, m):
    """Move m from neighbourhood voxel u stays inside the neighbourhood and every voxel it needs is walkable."""
    if cube_box[u, m, 0] < 0:
        return False
    for j in range(8):
        c = cube_box[u, m, j]
        if c < 0:
            break
        if not (pattern >> c) & 1:
            return False
    return True


@numba.njit(cache=True)
def _jps_mask(pattern, d, natural, direction_cost, cube_box):
    """Successor mask (bit e: keep neighbour e) of a voxel with neighbourhood walkable bits `pattern`
    reached by direction d (13: none, every legal move)."""
    legal = 0
    for e in range(27):
        if e != _NO_DIRECTION and _cube_move_free(pattern, cube_box, _NO_DIRECTION, e):
            legal |= 1 << e
    if d == _NO_DIRECTION:
        return legal
    # cheapest paths from p = voxel - d to the neighbourhood, avoiding the voxel itself (a tiny Dijkstra)
    big = np.int64(1) << 62
    dist = np.full(27, big, np.int64)
    done = np.zeros(27, np.bool_)
    dist[26 - d] = 0
    for _ in range(26):
        u, best = -1, big
        for i in range(27):
            if i != _NO_DIRECTION and not done[i] and dist[i] < best:
                u, best = i, dist[i]
        if u < 0:
            break
        done[u] = True
        for m in range(27):
            v = cube_box[u, m, 0]
            if v != _NO_DIRECTION and _cube_move_free(pattern, cube_box, u, m) and best + direction_cost[m] < dist[v]:
                dist[v] = best + direction_cost[m]
    mask = 0
    for e in range(27):
        if not (legal >> e) & 1:
            continue
        if not (natural[d] >> e) & 1:
            via = direction_cost[d] + direction_cost[e]
            if dist[e] < via:
                continue  # a strictly cheaper detour
            if (natural[e] >> d) & 1:
                # e contains d: the same two moves in canonical order, e first, cost the same; if that order
                # is legal here, the optimal paths through voxel + e are kept by it
                corner = cube_box[26 - d, e, 0]
                if _cube_move_free(pattern, cube_box, 26 - d, e) and _cube_move_free(pattern, cube_box, corner, d):
                    continue
        mask |= 1 << e
    return mask


# One 64-byte record per voxel (`_RECORD` int16 columns): the jump length along each direction (column
# slot[d]: the 6 straight, the 12 planar, then the 8 diagonal directions), then the voxel's neighbourhood
# pattern id in two 15-bit halves. A jump reads its voxel's record once; the successor masks of all the
# map's patterns (tens of thousands) form a table small enough to stay in cache. Pattern id 0 is a free
# neighbourhood.
_RECORD = JPS_BYTES_PER_VOXEL // 2
_PATTERN_LOW, _PATTERN_HIGH = 26, 27


@numba.njit(cache=True)
def _pattern_ids(cells, deltas, records):
    """Writes each walkable voxel's neighbourhood pattern id into `records`; returns (P,) int64 the pattern of
    each id (id 0: every neighbour walkable)."""
    ids = {np.int64(_ALL_FREE): np.int64(0)}
    for v in range(cells.shape[0]):
        if cells[v, 1] & 1:
            pattern = np.int64(0)
            for i in range(27):
                pattern |= (cells[v + deltas[i], 1] & 1) << i
            k = ids.get(pattern, -1)
            if k < 0:
                k = len(ids)
                ids[pattern] = k
            records[v, _PATTERN_LOW] = k & 32767
            records[v, _PATTERN_HIGH] = k >> 15
    patterns = np.empty(len(ids), np.int64)
    for pattern, k in ids.items():
        patterns[k] = pattern
    return patterns


@numba.njit(cache=True)
def _mask_table(patterns, natural, direction_cost, cube_box):
    """(P, 27) int64: the successor mask of each pattern id and arrival direction."""
    masks = np.empty((patterns.shape[0], 27), np.int64)
    for k in range(patterns.shape[0]):
        for d in range(27):
            masks[k, d] = _jps_mask(patterns[k], d, natural, direction_cost, cube_box)
    return masks


@numba.njit(cache=True, inline="always")
def _jps_successors(records, masks, node, d):
    """The successor mask of `node` reached by direction d (13: none)."""
    return masks[np.int64(records[node, _PATTERN_LOW]) | (np.int64(records[node, _PATTERN_HIGH]) << 15), d]


@numba.njit(cache=True)
def _jump_tables(cells, records, masks, deltas, natural, lower, slots):
    """Fills the jump columns of `records`: per voxel and direction d, the distance j > 0 to the first jump
    point of a jump from the voxel along d, or -j when the jump dies after j voxels, none a jump point (goals
    aside: a query checks its own). Line by line from the far end, since a jump from v is one step and then
    the jump from v + d; lower dimensions first, as a jump stops where one along a lower component from its
    voxels does."""
    order = np.argsort(slots)[1:]  # the directions by column (13, none, first): straight, planar, diagonal
    for d in order:
        column = slots[d]
        step = deltas[d]
        first, last, by = (cells.shape[0] - 1, -1, -1) if step > 0 else (0, cells.shape[0], 1)
        for v in range(first, last, by):
            w = v + step
            if not cells[v, 1] & 1 or not cells[w, 1] & 1:
                continue
            mask = _jps_successors(records, masks, w, d)
            stops = (mask & ~natural[d]) != 0
            for k in range(6):
                c = lower[d, k]
                if c < 0:
                    break
                stops = stops or ((mask >> c) & 1 and records[w, slots[c]] > 0)
            if stops:
                records[v, column] = 1
            elif not (mask >> d) & 1:
                records[v, column] = -1
            else:
                after = records[w, column]
                records[v, column] = after + 1 if after > 0 else after - 1


def _map_tables(cells, deltas, corner_cutting: bool):
    """The tables of one map, as `_jps_search` takes them: (records, masks, slot, direction_cost, ndim), where
    slot[d] is direction d's jump column in `records` (-1 for 13, none)."""
    natural, lower, direction_cost, ndim, cube_box = _jps_tables(corner_cutting)
    slot = np.full(27, -1, np.int64)
    slot[ndim == 1], slot[ndim == 2], slot[ndim == 3] = np.arange(6), np.arange(6, 18), np.arange(18, 26)
    records = np.zeros((len(cells), _RECORD), np.int16)
    masks = _mask_table(_pattern_ids(cells, deltas, records), natural, direction_cost, cube_box)
    _jump_tables(cells, records, masks, deltas, natural, lower, slot)
    return records, masks, slot, direction_cost, ndim
