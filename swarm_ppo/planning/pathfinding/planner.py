"""`VoxelPlanner`, the planners' public face: one map and a search workspace that is allocated once and reset
lazily (a per-voxel search stamp), so a query touches only the voxels it explores (on a 93 M-voxel map a
typical query takes under a millisecond, where clearing per-voxel arrays alone would take about a second),
answering A*, Dijkstra and jump-point queries, with landmarks (ALT) on request; `shortest_path` for a single
query; and the memory check. The workspace takes `BYTES_PER_VOXEL` (16) bytes per voxel of the map padded by
one blocked voxel on every side, plus `HEAP_ENTRY_BYTES` (20) per heap entry (the heap grows with the search
frontier), plus `LANDMARK_BYTES_PER_VOXEL` (4) per voxel and landmark, plus `JPS_BYTES_PER_VOXEL` (64) once a
jump-point search has run; a map that would not fit the memory available raises `PlannerError` before
anything is allocated."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from swarm_ppo.planning.pathfinding.costs import (
    _AXIS_COSTS,
    _NO_HEURISTIC,
    COST_UNIT,
    PATH_COSTS,
    _heuristic_kind,
    _move_tables,
    heuristic,
)
from swarm_ppo.planning.pathfinding.grid import _NEIGHBOURHOOD, PlannerError, _check_choice
from swarm_ppo.planning.pathfinding.heap import HEAP_ENTRY_BYTES
from swarm_ppo.planning.pathfinding.jps import _jps_search, _trace_jps
from swarm_ppo.planning.pathfinding.jps_tables import _ALL_26, JPS_BYTES_PER_VOXEL, _map_tables
from swarm_ppo.planning.pathfinding.landmarks import (
    LANDMARK_BYTES_PER_VOXEL,
    _farthest,
    _landmark_bound,
    _store_field,
)
from swarm_ppo.planning.pathfinding.search import _search, _trace

PLANNERS = ("astar", "dijkstra", "jps")
# one record per voxel of the padded map: cost so far (int64), then search stamp, parent move, walkable (int64)
BYTES_PER_VOXEL = 16
MAX_PADDED_VOXELS = 1 << 32  # voxel ids are uint32 in the heap
_INITIAL_HEAP = 1 << 12
_ALWAYS_FITS = 1 << 26  # bytes; smaller workspaces are not checked against the memory available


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

    `moves` is (A, 3) unit shifts (`swarm_ppo.core.moves`); `path_cost` and `corner_cutting` as in `costs`.
    `landmarks=K > 0` makes A* use landmark lower bounds as well (ALT; see `landmarks`): K whole-map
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
        self._jps = _map_tables(self._cells, self._deltas, self.corner_cutting)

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

    `walkable` is (X, Y, Z) bool (see `walkable_mask`); `moves` is (A, 3) from `swarm_ppo.core.moves`. For many
    queries on one map, build a `VoxelPlanner` once instead.
    """
    result = VoxelPlanner(walkable, moves, path_cost, corner_cutting).search(start, goal, algorithm)
    return None if result is None else result.path
