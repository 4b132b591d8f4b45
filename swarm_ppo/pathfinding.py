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

Memory: `BYTES_PER_VOXEL` (16) bytes per voxel of the map padded by one blocked voxel on every side, plus
`HEAP_ENTRY_BYTES` (20) per heap entry (the heap grows with the search frontier), plus
`LANDMARK_BYTES_PER_VOXEL` (4) per voxel and landmark. A map that would not fit
the memory available raises `PlannerError` before anything is allocated.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass

import numba
import numpy as np

from swarm_ppo.config import ConfigError

PLANNERS = ("astar", "dijkstra")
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
    cells[s, 0] = 0
    cells[s, 1] = (mark << 9) | 1
    size = _push(hf, hh, hn, 0, h0, h0, np.uint32(s))
    expanded = 0
    while size > 0:
        top, size = _pop(hf, hh, hn, size)
        node = np.int64(top)
        if cells[node, 1] >> 9 == closed:
            continue  # a stale entry: this voxel was already settled with a lower cost
        cells[node, 1] = (closed << 9) | (cells[node, 1] & 511)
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
            if size == hf.shape[0]:  # grow the heap; the workspace keeps the larger arrays for later searches
                hf2, hh2, hn2 = np.empty(2 * size, hf.dtype), np.empty(2 * size, hh.dtype), np.empty(2 * size, hn.dtype)
                hf2[:size], hh2[:size], hn2[:size] = hf, hh, hn
                hf, hh, hn = hf2, hh2, hn2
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
        """Optimal path from `start` to `goal` (voxel coordinates), or None if either is blocked or none exists."""
        _check_choice("data.planner", algorithm, PLANNERS)
        s, t = self._voxel_id(start, "start"), self._voxel_id(goal, "goal")
        if not self._cells[s, 1] & 1 or not self._cells[t, 1] & 1:
            return None
        self._search_id += 1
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
