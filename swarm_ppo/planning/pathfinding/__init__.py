"""Optimal single-agent paths over voxel grids, A*, Dijkstra and jump-point search written from scratch (paper
§2) for maps of any size that fits memory: the walkable mask and the neighbourhood (`grid`), the two cost models
and move rules with their lower bounds (`costs`), the heaps (`heap`), the A*/Dijkstra loop (`search`), the
landmark bound (`landmarks`), jump-point search and its per-map tables (`jps`, `jps_tables`), and
`VoxelPlanner`, which holds one map and answers queries with all of them (`planner`). The names below are the
public API; import them from here."""

# numba caches each kernel under its own file and does not notice edits to the kernels it inlines from
# sibling modules (heap.py into search.py, search.py into jps.py, ...): after editing one, touch the modules
# that call it, or delete their __pycache__, so the cached machine code is rebuilt.

from swarm_ppo.planning.pathfinding.costs import COST_UNIT, PATH_COSTS, heuristic, move_costs, path_cost_of
from swarm_ppo.planning.pathfinding.grid import PlannerError, walkable_mask
from swarm_ppo.planning.pathfinding.heap import HEAP_ENTRY_BYTES
from swarm_ppo.planning.pathfinding.jps_tables import JPS_BYTES_PER_VOXEL
from swarm_ppo.planning.pathfinding.landmarks import LANDMARK_BYTES_PER_VOXEL
from swarm_ppo.planning.pathfinding.planner import (
    BYTES_PER_VOXEL,
    MAX_PADDED_VOXELS,
    PLANNERS,
    SearchResult,
    VoxelPlanner,
    available_memory,
    planner_bytes,
    shortest_path,
)

__all__ = [
    "BYTES_PER_VOXEL",
    "COST_UNIT",
    "HEAP_ENTRY_BYTES",
    "JPS_BYTES_PER_VOXEL",
    "LANDMARK_BYTES_PER_VOXEL",
    "MAX_PADDED_VOXELS",
    "PATH_COSTS",
    "PLANNERS",
    "PlannerError",
    "SearchResult",
    "VoxelPlanner",
    "available_memory",
    "heuristic",
    "move_costs",
    "path_cost_of",
    "planner_bytes",
    "shortest_path",
    "walkable_mask",
]
