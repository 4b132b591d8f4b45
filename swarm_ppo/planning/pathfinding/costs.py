"""The two cost models and two move rules (docs/maps.md), in the exact integer cost units the searches add up:
`path_cost="moves"` (the paper's, the default, what the reward path b(s) is planned with unless a run asks
otherwise) costs 1 per move, so a path's cost is its move count; `path_cost="octile"` (the Moving AI 3D voxel
benchmark's) costs 1, √2 or √3 for a move that changes one, two or three coordinates. Under
`corner_cutting=True` (the paper's, the default) a move is legal when its destination is walkable; under
`corner_cutting=False` (the benchmark's, as in Sturtevant's HOG2 `VoxelGrid::CanMove`) only when every voxel of
the box spanned by its two ends is walkable, outside the map being blocked. Here are the per-move tables of both
(`_move_tables`), the cost of a move or a path, and the A* lower bound of each cost model (`_heuristic`)."""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

from swarm_ppo.planning.pathfinding.grid import _check_choice

PATH_COSTS = ("moves", "octile")
# Costs are integers in units of 2**-32, the move costs 1, √2, √3 rounded once: sums are then exact, so
# paths of equal cost tie exactly and the (f, h) tie-break steers A* straight through open space; float sums
# differ in their last bits by the order of the moves, which breaks the ties and floods the search (80x
# slower per query on the tiled open map of docs/maps.md). The rounding is below 1.2e-10 per move.
COST_UNIT = 1 << 32
_AXIS_COSTS = np.array([0, COST_UNIT, round(math.sqrt(2) * COST_UNIT), round(math.sqrt(3) * COST_UNIT)], np.int64)
_NO_HEURISTIC, _MOVE_COUNT, _OCTILE = 0, 1, 2


def move_costs(moves: np.ndarray, path_cost: str = "moves") -> np.ndarray:
    """(A,) float64 cost of each move: 1 (moves), or sqrt(number of coordinates it changes) (octile)."""
    _check_choice("data.path_cost", path_cost, PATH_COSTS)
    moves = np.asarray(moves)
    return np.ones(len(moves)) if path_cost == "moves" else np.sqrt((moves != 0).sum(1).astype(np.float64))


def path_cost_of(path: np.ndarray, path_cost: str = "moves") -> float:
    """Cost of an (L, 3) voxel path under `path_cost` (0 for a single voxel)."""
    return float(move_costs(np.diff(np.asarray(path), axis=0), path_cost).sum())


def _max_step_l1(moves: np.ndarray) -> int:
    return int(np.abs(np.asarray(moves)).sum(1).max())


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


def _heuristic_kind(path_cost: str) -> int:
    return _MOVE_COUNT if path_cost == "moves" else _OCTILE


def heuristic(a, b, moves: np.ndarray, path_cost: str = "moves") -> float:
    """The A* heuristic from voxel `a` to voxel `b` (a lower bound on their path cost)."""
    _check_choice("data.path_cost", path_cost, PATH_COSTS)
    d = np.asarray(b, np.int64) - np.asarray(a, np.int64)
    bound = _heuristic(_heuristic_kind(path_cost), int(d[0]), int(d[1]), int(d[2]), _max_step_l1(moves), _AXIS_COSTS)
    return bound / COST_UNIT
