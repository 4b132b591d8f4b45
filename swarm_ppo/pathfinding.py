"""A* and Dijkstra over a voxel grid, written from scratch (paper §2), for maps of any size that fits memory.

Two cost models (docs/maps.md):

- `path_cost="moves"` (the paper's, and the default): every move costs 1, so a path's cost is its move count.
  This is what the reward path b(s) is planned with unless a run asks otherwise.
- `path_cost="octile"` (the Moving AI 3D voxel benchmark's): a move that changes one, two or three
  coordinates costs 1, √2 or √3.

and two move rules:

- `corner_cutting=True` (the paper's, the default): a move is legal when its destination is walkable.
- `corner_cutting=False` (the benchmark's, as in Sturtevant's HOG2 `VoxelGrid::CanMove`): a move is legal
  only when every voxel of the box spanned by its two ends is walkable; outside the map is blocked.

The paper's "walkable function": a voxel is walkable for an agent of footprint (x, y, z) when the box of
that size anchored at it, clipped to the map, holds no obstacle (`walkable_mask`).

`VoxelPlanner` holds one map and a search workspace that is allocated once and reset lazily (a per-voxel
search stamp), so a query touches only the voxels it explores: on a 93 M-voxel map a typical query takes
under a millisecond, where clearing per-voxel arrays alone would take about a second. Both searches share
one binary-heap loop compiled with numba; Dijkstra is that loop with a zero heuristic. Heap entries are ordered by
(f, h, voxel id): ties on f pop the entry closest to the goal first, which keeps A* from flooding the
equal-cost plateaus of a grid, and the voxel id makes the order total, so results are deterministic.

Landmarks (ALT: A*, landmarks and the triangle inequality; Goldberg & Harrelson, SODA 2005), opt-in with
`VoxelPlanner(..., landmarks=K)` for maps whose geometry forces long detours, where the octile bound is far
below the true cost (it barely helps on dense small clutter: docs/maps.md, "Planner speed"): K whole-map
Dijkstra searches from farthest-point landmarks give exact cost fields d_k, and A* uses
h(v) = max(octile(v, goal), max_k |d_k(goal) - d_k(v)|). The move
graph is symmetric (a move is legal both ways: the box its ends span is the same, and both ends are
walkable; the reverse move costs the same), so by the triangle inequality both terms are lower bounds.

Jump-point search (`search(..., "jps")`; Harabor & Grastien, AAAI 2011, in 3-D after Nobes et al., SoCS
2022), for the 26 moves under the octile cost, with or without corner cutting: A* over jump points only,
where a jump along a line of free voxels costs one table look-up instead of a heap entry per voxel. It
settles 5-10x fewer points than A* settles voxels on the 93 M-voxel maps of docs/maps.md ("Planner
speed"); its tables cost `JPS_BYTES_PER_VOXEL` and are built by the first query or `prepare_jps()`. The
pruning rule, why it is exact and how the tables are filled are in the comment above `_jps_tables`.

Memory: `BYTES_PER_VOXEL` (16) bytes per voxel of the map padded by one blocked voxel on every side, plus
`HEAP_ENTRY_BYTES` (20) per heap entry (the heap grows with the search frontier), plus
`LANDMARK_BYTES_PER_VOXEL` (4) per voxel and landmark, plus `JPS_BYTES_PER_VOXEL` (64) once a jump-point
search has run. A map that would not fit the memory available raises `PlannerError` before anything is
allocated.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass

import numba
import numpy as np

from swarm_ppo.config import ConfigError

PLANNERS = ("astar", "dijkstra", "jps")
PATH_COSTS = ("moves", "octile")
# one record per voxel of the padded map: cost so far (int64), then search stamp, parent move, walkable (int64)
BYTES_PER_VOXEL = 16
HEAP_ENTRY_BYTES = 8 + 8 + 4  # f and h (int64 cost units), voxel id (uint32)
LANDMARK_BYTES_PER_VOXEL = 4  # per landmark: its cost field as float32
# Costs are integers in units of 2**-32, the move costs 1, √2, √3 rounded once: sums are then exact, so
# paths of equal cost tie exactly and the (f, h) tie-break steers A* straight through open space; float sums
# differ in their last bits by the order of the moves, which breaks the ties and floods the search (80x
# slower per query on the tiled open map of docs/maps.md). The rounding is below 1.2e-10 per move.
COST_UNIT = 1 << 32
_AXIS_COSTS = np.array([0, COST_UNIT, round(math.sqrt(2) * COST_UNIT), round(math.sqrt(3) * COST_UNIT)], np.int64)
MAX_PADDED_VOXELS = 1 << 32  # voxel ids are uint32 in the heap
_INITIAL_HEAP = 1 << 12
_ALWAYS_FITS = 1 << 26  # bytes; smaller workspaces are not checked against the memory available
_NO_HEURISTIC, _MOVE_COUNT, _OCTILE = 0, 1, 2


class PlannerError(ConfigError):
    """A planning request that cannot run (bad key value, a point outside the map, a map too large for memory).

    A ConfigError, so every command-line entry point reports it in one line with exit status 2."""


def walkable_mask(obstacles: np.ndarray, footprint: tuple[int, int, int] | list[int]) -> np.ndarray:
    """(..., X, Y, Z) bool: the box of `footprint` anchored at each voxel (clipped to the map) is free."""
    blocked = obstacles.astype(bool)
    for axis, extent in zip((-3, -2, -1), footprint, strict=True):
        grown = blocked.copy()
        n = blocked.shape[axis]
        for shift in range(1, min(extent, n)):
            # voxel i is blocked if voxel i + shift (still inside the map) is an obstacle
            dst = [slice(None)] * blocked.ndim
            src = [slice(None)] * blocked.ndim
            dst[axis] = slice(0, n - shift)
            src[axis] = slice(shift, n)
            grown[tuple(dst)] |= blocked[tuple(src)]
        blocked = grown
    return ~blocked


# ---------------------------------------------------------------- the packed int64 heap of swarm_ppo.oracle
@numba.njit(cache=True, inline="always")
def _heap_push(heap, size, key):
    i = size
    heap[i] = key
    while i > 0:
        parent = (i - 1) >> 1
        if heap[parent] <= key:
            break
        heap[i] = heap[parent]
        i = parent
    heap[i] = key
    return size + 1


@numba.njit(cache=True, inline="always")
def _heap_pop(heap, size):
    top = heap[0]
    size -= 1
    last = heap[size]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and heap[child + 1] < heap[child]:
            child += 1
        if heap[child] >= last:
            break
        heap[i] = heap[child]
        i = child
    heap[i] = last
    return top, size


# ---------------------------------------------------------------- the planner's (f, h, voxel) heap
@numba.njit(cache=True, inline="always")
def _before(fa, ha, na, fb, hb, nb):
    return fa < fb or (fa == fb and (ha < hb or (ha == hb and na < nb)))


@numba.njit(cache=True, inline="always")
def _push(hf, hh, hn, size, f, h, n):
    i = size
    while i > 0:
        parent = (i - 1) >> 1
        if not _before(f, h, n, hf[parent], hh[parent], hn[parent]):
            break
        hf[i], hh[i], hn[i] = hf[parent], hh[parent], hn[parent]
        i = parent
    hf[i], hh[i], hn[i] = f, h, n
    return size + 1


@numba.njit(cache=True, inline="always")
def _pop(hf, hh, hn, size):
    """Removes the first entry; returns its voxel id and the new size."""
    top = hn[0]
    size -= 1
    lf, lh, ln = hf[size], hh[size], hn[size]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and _before(hf[child + 1], hh[child + 1], hn[child + 1], hf[child], hh[child], hn[child]):
            child += 1
        if not _before(hf[child], hh[child], hn[child], lf, lh, ln):
            break
        hf[i], hh[i], hn[i] = hf[child], hh[child], hn[child]
        i = child
    hf[i], hh[i], hn[i] = lf, lh, ln
    return top, size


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
def _grown(hf, hh, hn, size):
    """The heap arrays doubled, their first `size` entries copied: the workspace keeps the larger arrays for
    later searches."""
    hf2, hh2, hn2 = np.empty(2 * size, hf.dtype), np.empty(2 * size, hh.dtype), np.empty(2 * size, hn.dtype)
    hf2[:size], hh2[:size], hn2[:size] = hf, hh, hn
    return hf2, hh2, hn2


@numba.njit(cache=True)
def _heuristic(kind, dx, dy, dz, max_step_l1, axis_costs):
    """Lower bound, in cost units, on the cost to a voxel |(dx, dy, dz)| away; consistent for its cost model."""
    dx, dy, dz = abs(dx), abs(dy), abs(dz)
    if kind == _MOVE_COUNT:
        # max(Chebyshev, ceil(L1 / max_step_l1)): no unit move changes an axis by more than 1 or the L1
        # norm by more than max_step_l1; both bounds change by at most 1 per move, so the max is consistent.
        return max(max(dx, max(dy, dz)), (dx + dy + dz + max_step_l1 - 1) // max_step_l1) * axis_costs[1]
    if kind == _OCTILE:
        # The octile distance: the free-space distance of the 26 moves costing 1, √2, √3 (as rounded). A metric
        # that no move undercuts (a move is a free-space path), hence admissible and consistent for every move
        # set under the octile costs, with or without corner cutting.
        lo = min(dx, min(dy, dz))
        hi = max(dx, max(dy, dz))
        mid = dx + dy + dz - lo - hi
        return lo * axis_costs[3] + (mid - lo) * axis_costs[2] + (hi - mid) * axis_costs[1]
    return 0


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


# ---------------------------------------------------------------- move tables
# The 3x3x3 neighbourhood: offset (ox, oy, oz) has index 9 (ox+1) + 3 (oy+1) + (oz+1).
_NEIGHBOURHOOD = np.array([(i // 9 - 1, i // 3 % 3 - 1, i % 3 - 1) for i in range(27)], np.int64)


@functools.lru_cache(maxsize=64)
def _move_tables(moves_bytes: bytes, corner_cutting: bool, path_cost: str):
    """Per move set: each move's destination in the neighbourhood, the neighbourhood voxels it needs free
    besides its start (its destination, or its whole box without corner cutting) as (A, 8) with lengths,
    the union of those, the move costs and the largest L1 step."""
    moves = np.frombuffer(moves_bytes, np.int64).reshape(-1, 3)
    boxes = []
    for m in moves:
        spans = [range(min(c, 0), max(c, 0) + 1) for c in m] if not corner_cutting else [[c] for c in m]
        boxes.append([(ox + 1) * 9 + (oy + 1) * 3 + oz + 1 for ox in spans[0] for oy in spans[1] for oz in spans[2]
                      if (ox, oy, oz) != (0, 0, 0)])
    box = np.zeros((len(boxes), 8), np.int64)
    for a, b in enumerate(boxes):
        box[a, : len(b)] = b
    box_len = np.array([len(b) for b in boxes], np.int64)
    needed = np.unique(np.concatenate([np.array(b, np.int64) for b in boxes]))
    move_nb = ((moves + 1) @ np.array([9, 3, 1])).astype(np.int64)
    units = _AXIS_COSTS[(moves != 0).sum(1)] if path_cost == "octile" else np.full(len(moves), COST_UNIT, np.int64)
    return move_nb, box, box_len, needed, units, _max_step_l1(moves)


# ---------------------------------------------------------------- jump-point search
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
# direction and a jump is one look-up plus a check for the goal (`_goal_on_the_way`). Successor masks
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


# ---------------------------------------------------------------- public interface
def move_costs(moves: np.ndarray, path_cost: str = "moves") -> np.ndarray:
    """(A,) float64 cost of each move: 1 (moves), or sqrt(number of coordinates it changes) (octile)."""
    _check_choice("data.path_cost", path_cost, PATH_COSTS)
    moves = np.asarray(moves)
    return np.ones(len(moves)) if path_cost == "moves" else np.sqrt((moves != 0).sum(1).astype(np.float64))


def path_cost_of(path: np.ndarray, path_cost: str = "moves") -> float:
    """Cost of an (L, 3) voxel path under `path_cost` (0 for a single voxel)."""
    return float(move_costs(np.diff(np.asarray(path), axis=0), path_cost).sum())


def _heuristic_kind(path_cost: str) -> int:
    return _MOVE_COUNT if path_cost == "moves" else _OCTILE


def heuristic(a, b, moves: np.ndarray, path_cost: str = "moves") -> float:
    """The A* heuristic from voxel `a` to voxel `b` (a lower bound on their path cost)."""
    _check_choice("data.path_cost", path_cost, PATH_COSTS)
    d = np.asarray(b, np.int64) - np.asarray(a, np.int64)
    bound = _heuristic(_heuristic_kind(path_cost), int(d[0]), int(d[1]), int(d[2]), _max_step_l1(moves), _AXIS_COSTS)
    return bound / COST_UNIT


def planner_bytes(shape, landmarks: int = 0) -> int:
    """Bytes a `VoxelPlanner` allocates for a map of `shape` (X, Y, Z), before its heap grows."""
    padded = math.prod(int(s) + 2 for s in shape)
    return padded * (BYTES_PER_VOXEL + LANDMARK_BYTES_PER_VOXEL * landmarks) + _INITIAL_HEAP * HEAP_ENTRY_BYTES


def available_memory() -> int:
    """Bytes of memory available to this process now (Linux MemAvailable; else the physical memory)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


@dataclass
class SearchResult:
    path: np.ndarray  # (L, 3) int64 voxels start..goal inclusive
    cost: float  # under the planner's path_cost
    expanded: int  # voxels settled by the search


class VoxelPlanner:
    """Optimal paths on one (X, Y, Z) walkable grid, any number of queries, with a reused workspace.

    `moves` is (A, 3) unit shifts (`swarm_ppo.moves`); `path_cost` and `corner_cutting` as in the module doc.
    `landmarks=K > 0` makes A* use landmark lower bounds as well (ALT; see the module doc): K whole-map
    Dijkstra searches when the planner is built, and `LANDMARK_BYTES_PER_VOXEL * K` more bytes per voxel.
    """

    def __init__(self, walkable: np.ndarray, moves: np.ndarray, path_cost: str = "moves",
                 corner_cutting: bool = True, landmarks: int = 0):
        _check_choice("data.path_cost", path_cost, PATH_COSTS)
        if not isinstance(landmarks, int | np.integer) or landmarks < 0:
            raise PlannerError(f"landmarks={landmarks!r} must be an integer >= 0 (0: plain A*)")
        walkable = np.asarray(walkable)
        if walkable.ndim != 3 or min(walkable.shape) < 1:
            raise PlannerError(f"walkable must be a non-empty (X, Y, Z) grid, got shape {walkable.shape}")
        moves = np.ascontiguousarray(moves, dtype=np.int64)
        if moves.ndim != 2 or moves.shape[1] != 3 or len(moves) > 255 or not len(moves) \
                or np.abs(moves).max() > 1 or not np.abs(moves).sum(1).all():
            raise PlannerError(f"moves must be (A, 3) unit shifts with 1 <= A <= 255, got {moves.tolist()}")
        self.shape = tuple(int(s) for s in walkable.shape)
        padded_shape = tuple(s + 2 for s in self.shape)
        padded = math.prod(padded_shape)
        label = "x".join(map(str, self.shape))
        if padded >= MAX_PADDED_VOXELS:
            raise PlannerError(f"the {label} map has too many voxels to plan on: at most {MAX_PADDED_VOXELS - 1} "
                               "including a one-voxel border; crop or down-sample it (data.crop, data.size)")
        need = planner_bytes(self.shape, int(landmarks))
        free = available_memory() if need > _ALWAYS_FITS else need  # skip the look-up for the many small maps
        if need > free:
            per_voxel = f"{BYTES_PER_VOXEL + LANDMARK_BYTES_PER_VOXEL * landmarks} bytes per voxel" + \
                (f" with {landmarks} landmarks" if landmarks else "")
            raise PlannerError(f"planning on the {label} map needs {need / 2**30:.2f} GiB ({per_voxel}) but "
                               f"{free / 2**30:.2f} GiB of memory is available; crop or down-sample it "
                               "(data.crop, data.size)")
        self.moves, self.path_cost, self.corner_cutting = moves, path_cost, bool(corner_cutting)
        # Written whole here, so every page is in memory before the first search: no page faults in a query.
        self._cells = np.zeros((padded, 2), np.int64)
        # the walkable bit; the border stays blocked: outside the map is never legal
        self._cells.reshape(*padded_shape, 2)[1:-1, 1:-1, 1:-1, 1] = walkable
        self._stride_y = padded_shape[2]
        self._stride_x = padded_shape[1] * padded_shape[2]
        self._deltas = _NEIGHBOURHOOD @ np.array([self._stride_x, self._stride_y, 1], np.int64)
        self._move_nb, self._box, self._box_len, self._needed, self._move_cost, self._max_step_l1 = \
            _move_tables(moves.tobytes(), self.corner_cutting, path_cost)
        self._search_id = 0  # stamps 2 id and 2 id + 1 in 55 bits: they never wrap
        self._heap = (np.empty(_INITIAL_HEAP, np.int64), np.empty(_INITIAL_HEAP, np.int64),
                      np.empty(_INITIAL_HEAP, np.uint32))
        self._fields = np.empty((1, 0), np.float32)  # (padded voxels, K) landmark cost fields
        self._margin = 0
        self.landmarks = np.empty((0, 3), np.int64)  # (K, 3) landmark voxels
        self._jps = None  # jump-point search tables, built by its first query
        if landmarks:
            self._place_landmarks(walkable, int(landmarks))

    def _place_landmarks(self, walkable: np.ndarray, count: int) -> None:
        """Farthest-point landmarks (Goldberg & Harrelson 2005): the first voxel of the largest face-connected
        free region, then each time the voxel farthest from its nearest landmark, with each landmark's exact
        cost field from a whole-map Dijkstra search."""
        from scipy import ndimage

        moves = {tuple(m) for m in self.moves.tolist()}
        if any((-a, -b, -c) not in moves for a, b, c in moves):
            raise PlannerError("landmarks need a symmetric move set (every move's reverse a move too): the "
                               "landmark bound |d(L, goal) - d(L, v)| assumes costs are the same both ways")
        labels, found = ndimage.label(walkable)
        if not found:
            return
        largest = np.bincount(labels.ravel())[1:].argmax() + 1
        first = np.unravel_index(np.argmax(labels == largest), self.shape)
        del labels
        self._fields = np.empty((len(self._cells), count), np.float32)
        source, largest_cost, chosen = self._voxel_id(tuple(int(c) for c in first), "landmark"), 0, []
        no_fields = np.empty((1, 0), np.float32)
        for k in range(count):
            if k:
                source = int(_farthest(self._fields, k))
            chosen.append(source)
            self._search_id += 1
            _, _, _, *heap = _search(self._cells, self._stride_x, self._stride_y, self._deltas, self._move_nb,
                                     self._move_cost, self.moves, self._box, self._box_len, self._needed, source, -1,
                                     _NO_HEURISTIC, self._max_step_l1, _AXIS_COSTS, no_fields, 0,
                                     2 * self._search_id, *self._heap)
            self._heap = tuple(heap)
            largest_cost = max(largest_cost, _store_field(self._cells, 2 * self._search_id + 1, COST_UNIT,
                                                          self._fields, k))
        # float32 rounds each cost by at most 2**-24 of it, so a difference of two by at most 2**-23 of the
        # largest: the bound is lowered by twice that, and stays below the true cost
        self._margin = (largest_cost >> 22) + 2
        ids = np.array(chosen, np.int64)
        self.landmarks = np.stack([ids // self._stride_x, ids // self._stride_y % (self._stride_x // self._stride_y),
                                   ids % self._stride_y], 1) - 1

    def prepare_jps(self) -> None:
        """Builds the jump-point tables now (else the first 'jps' query does): `JPS_BYTES_PER_VOXEL` per voxel,
        the jump along each direction and the neighbourhood pattern, and the successor masks per pattern."""
        if self._jps is not None:
            return
        if self.path_cost != "octile" or {tuple(m) for m in self.moves.tolist()} != _ALL_26:
            raise PlannerError("planner 'jps' needs the 26 moves and path_cost 'octile' (its natural successors "
                               f"assume them); got {len(self.moves)} moves and path_cost {self.path_cost!r}")
        if max(self.shape) >= 1 << 15:
            raise PlannerError(f"planner 'jps' stores jump lengths as int16: the {'x'.join(map(str, self.shape))} "
                               "map has a side of 32768 voxels or more; crop it or use 'astar'")
        need = len(self._cells) * JPS_BYTES_PER_VOXEL
        if need > _ALWAYS_FITS and need > available_memory():
            raise PlannerError(f"planner 'jps' on the {'x'.join(map(str, self.shape))} map needs {need / 2**30:.2f} "
                               f"GiB more ({JPS_BYTES_PER_VOXEL} bytes per voxel) but {available_memory() / 2**30:.2f} "
                               "GiB of memory is available; use 'astar'")
        natural, lower, direction_cost, ndim, cube_box = _jps_tables(self.corner_cutting)
        slot = np.full(27, -1, np.int64)
        slot[ndim == 1], slot[ndim == 2], slot[ndim == 3] = np.arange(6), np.arange(6, 18), np.arange(18, 26)
        records = np.zeros((len(self._cells), _RECORD), np.int16)
        masks = _mask_table(_pattern_ids(self._cells, self._deltas, records), natural, direction_cost, cube_box)
        _jump_tables(self._cells, records, masks, self._deltas, natural, lower, slot)
        self._jps = (records, masks, slot, direction_cost, ndim)

    def _search_jps(self, s: int, t: int) -> SearchResult | None:
        records, masks, slot, direction_cost, ndim = self._jps
        mark = 2 * self._search_id
        try:
            found, cost, expanded, *heap = _jps_search(
                self._cells, records, masks, slot, self._stride_x, self._stride_y, self._deltas, s, t,
                direction_cost, ndim, _AXIS_COSTS, mark, *self._heap)
        except MemoryError:
            raise PlannerError(f"the search on the {'x'.join(map(str, self.shape))} map ran out of memory growing "
                               f"its heap ({HEAP_ENTRY_BYTES} bytes per entry)") from None
        self._heap = tuple(heap)
        if not found:
            return None
        path = _trace_jps(self._cells, self._deltas, direction_cost, s, t, mark + 1, self._stride_x, self._stride_y)
        return SearchResult(path, cost / COST_UNIT, int(expanded))

    def _voxel_id(self, point, name: str) -> int:
        p = tuple(point)
        if len(p) != 3 or not all(isinstance(c, int | np.integer) and 0 <= c < s
                                  for c, s in zip(p, self.shape, strict=True)):
            raise PlannerError(f"{name} {list(p)} must be three integer coordinates inside the "
                               f"{'x'.join(map(str, self.shape))} map (0-based)")
        return int((p[0] + 1) * self._stride_x + (p[1] + 1) * self._stride_y + p[2] + 1)

    def heuristic(self, voxel, goal) -> float:
        """The lower bound A* uses from `voxel` to `goal`: the move-count or octile bound, and with landmarks
        the largest of that and the landmark bound."""
        v, t = self._voxel_id(voxel, "voxel"), self._voxel_id(goal, "goal")
        bound = heuristic(voxel, goal, self.moves, self.path_cost)
        if self._fields.shape[1]:
            bound = max(bound, _landmark_bound(self._fields[v], self._fields[t], self._margin, _AXIS_COSTS) / COST_UNIT)
        return bound

    def search(self, start, goal, algorithm: str = "astar") -> SearchResult | None:
        """Optimal path from `start` to `goal` (voxel coordinates), or None if either is blocked or none exists.

        `algorithm="jps"` (jump-point search) needs the 26 moves and the octile cost; its first query builds
        its tables (`JPS_BYTES_PER_VOXEL` more bytes per voxel)."""
        _check_choice("data.planner", algorithm, PLANNERS)
        s, t = self._voxel_id(start, "start"), self._voxel_id(goal, "goal")
        if algorithm == "jps":
            self.prepare_jps()
        if not self._cells[s, 1] & 1 or not self._cells[t, 1] & 1:
            return None
        self._search_id += 1
        if algorithm == "jps":
            return self._search_jps(s, t)
        kind = _heuristic_kind(self.path_cost) if algorithm == "astar" else _NO_HEURISTIC
        try:
            found, cost, expanded, *heap = _search(
                self._cells, self._stride_x, self._stride_y, self._deltas, self._move_nb, self._move_cost, self.moves,
                self._box, self._box_len, self._needed, s, t, kind, self._max_step_l1, _AXIS_COSTS, self._fields,
                self._margin, 2 * self._search_id, *self._heap)
        except MemoryError:
            raise PlannerError(f"the search on the {'x'.join(map(str, self.shape))} map ran out of memory growing "
                               f"its heap ({HEAP_ENTRY_BYTES} bytes per entry)") from None
        self._heap = tuple(heap)
        if not found:
            return None
        path = _trace(self._cells, self._deltas, self._move_nb, s, t, self._stride_x, self._stride_y)
        return SearchResult(path, cost / COST_UNIT, int(expanded))


def shortest_path(walkable: np.ndarray, moves: np.ndarray, start, goal, algorithm: str = "astar",
                  path_cost: str = "moves", corner_cutting: bool = True) -> np.ndarray | None:
    """Optimal path as (L, 3) int64 voxels from `start` to `goal` inclusive, or None.

    `walkable` is (X, Y, Z) bool (see `walkable_mask`); `moves` is (A, 3) from `swarm_ppo.moves`. For many
    queries on one map, build a `VoxelPlanner` once instead.
    """
    result = VoxelPlanner(walkable, moves, path_cost, corner_cutting).search(start, goal, algorithm)
    return None if result is None else result.path


def _check_choice(key: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise PlannerError(f"{key}={value!r} is not allowed; choose one of {', '.join(allowed)}")


def _max_step_l1(moves: np.ndarray) -> int:
    return int(np.abs(np.asarray(moves)).sum(1).max())
