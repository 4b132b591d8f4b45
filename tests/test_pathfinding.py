"""A* and Dijkstra against each other and against scipy's csgraph Dijkstra on independently built graphs
(both cost models, with and without corner cutting), hand-built corner cases, the heuristic's properties,
workspace reuse and the memory check."""

import itertools
import math
import zlib

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from swarm_ppo.core.config import Config, ConfigError, DataConfig, EnvConfig, validate
from swarm_ppo.core.moves import MOVES
from swarm_ppo.env.reference import grid_graph
from swarm_ppo.maps import dataset
from swarm_ppo.planning import pathfinding
from swarm_ppo.planning.pathfinding import (
    PlannerError,
    VoxelPlanner,
    heuristic,
    path_cost_of,
    shortest_path,
    walkable_mask,
)


def reference_distance(walkable: np.ndarray, moves: np.ndarray, start, goal) -> float:
    """Unit-cost shortest-path length by scipy's Dijkstra on a graph built from the grid with plain NumPy."""
    dist = dijkstra(grid_graph(walkable, moves), directed=True, indices=np.ravel_multi_index(start, walkable.shape))
    return dist[np.ravel_multi_index(goal, walkable.shape)]


def reference_walkable(obstacles: np.ndarray, footprint) -> np.ndarray:
    """The walkable function by its definition, voxel by voxel."""
    out = np.zeros(obstacles.shape, dtype=bool)
    for v in np.ndindex(*obstacles.shape):
        box = tuple(slice(v[k], min(v[k] + footprint[k], obstacles.shape[k])) for k in range(3))
        out[v] = not obstacles[box].any()
    return out


def assert_valid_path(path, walkable, moves, start, goal):
    assert tuple(path[0]) == tuple(start) and tuple(path[-1]) == tuple(goal)
    assert walkable[tuple(path.T)].all()
    steps = {tuple(s) for s in np.diff(path, axis=0)}
    assert steps <= {tuple(m) for m in moves}


@pytest.mark.parametrize("moves_name", list(MOVES))
def test_lengths_match_scipy_on_random_grids(moves_name):
    rng = np.random.default_rng(123)
    moves = MOVES[moves_name]
    checked = unreachable = 0
    for _ in range(60):
        shape = tuple(rng.integers(3, 11, size=3))
        obstacles = rng.random(shape) < rng.uniform(0.1, 0.45)
        footprint = tuple(rng.integers(1, 3, size=3))
        walkable = walkable_mask(obstacles, footprint)
        start = tuple(int(c) for c in rng.integers(0, shape))
        goal = tuple(s - 1 for s in shape)
        walkable[start] = walkable[goal] = True
        expected = reference_distance(walkable, moves, start, goal)
        a = shortest_path(walkable, moves, start, goal, "astar")
        d = shortest_path(walkable, moves, start, goal, "dijkstra")
        if np.isinf(expected):
            assert a is None and d is None
            unreachable += 1
            continue
        assert len(a) - 1 == expected and len(d) - 1 == expected
        assert_valid_path(a, walkable, moves, start, goal)
        assert_valid_path(d, walkable, moves, start, goal)
        checked += 1
    assert checked > 20 and unreachable > 0  # both branches were exercised


def test_walkable_mask_matches_definition():
    rng = np.random.default_rng(7)
    for footprint in [(1, 1, 1), (2, 1, 1), (2, 3, 1), (3, 3, 3)]:
        obstacles = rng.random((6, 5, 7)) < 0.15
        np.testing.assert_array_equal(walkable_mask(obstacles, footprint), reference_walkable(obstacles, footprint))
    batch = rng.random((4, 5, 5, 5)) < 0.2  # leading batch axes are allowed
    np.testing.assert_array_equal(walkable_mask(batch, (2, 2, 2))[2], reference_walkable(batch[2], (2, 2, 2)))


def test_hand_computed_paths():
    free = np.ones((4, 4, 4), dtype=bool)
    # face moves: Manhattan distance 9; moore26: Chebyshev distance 3; paper12: L1 9 -> at least 5 moves
    assert len(shortest_path(free, MOVES["face6"], (0, 0, 0), (3, 3, 3))) - 1 == 9
    assert len(shortest_path(free, MOVES["moore26"], (0, 0, 0), (3, 3, 3))) - 1 == 3
    assert len(shortest_path(free, MOVES["paper12"], (0, 0, 0), (3, 3, 3))) - 1 == 5
    wall = free.copy()
    wall[1, :, :] = False  # a full wall: no path
    assert shortest_path(wall, MOVES["moore26"], (0, 0, 0), (3, 3, 3)) is None
    wall[1, 3, 3] = True  # one hole in the far corner of the wall
    path = shortest_path(wall, MOVES["face6"], (0, 0, 0), (3, 3, 3), "dijkstra")
    assert (1, 3, 3) in {tuple(p) for p in path} and len(path) - 1 == 9


def test_bad_inputs():
    with pytest.raises(ValueError, match="data.planner"):
        shortest_path(np.ones((3, 3, 3), bool), MOVES["face6"], (0, 0, 0), (2, 2, 2), "bfs")
    blocked_start = np.ones((3, 3, 3), bool)
    blocked_start[0, 0, 0] = False
    assert shortest_path(blocked_start, MOVES["face6"], (0, 0, 0), (2, 2, 2)) is None


# ---------------------------------------------------------------- cost models and the corner rule
def box_is_free(walkable, u, v) -> bool:
    """The corner rule by its definition: every voxel of the box spanned by u and v is walkable."""
    ranges = [range(min(a, b), max(a, b) + 1) for a, b in zip(u, v, strict=True)]
    return all(walkable[p] for p in itertools.product(*ranges))


def reference_costs(walkable, moves, path_cost, corner_cutting, source) -> np.ndarray:
    """Distances from `source` to every voxel (flat, np.inf if unreachable), by scipy's Dijkstra on a graph
    built voxel by voxel in plain Python: a move of k changed coordinates costs 1 (moves) or sqrt(k) (octile)."""
    shape = walkable.shape
    rows, cols, weights = [], [], []
    for u in np.ndindex(*shape):
        if not walkable[u]:
            continue
        for m in moves:
            v = tuple(int(a + b) for a, b in zip(u, m, strict=True))
            if not all(0 <= c < s for c, s in zip(v, shape, strict=True)) or not walkable[v]:
                continue
            if not corner_cutting and not box_is_free(walkable, u, v):
                continue
            rows.append(np.ravel_multi_index(u, shape))
            cols.append(np.ravel_multi_index(v, shape))
            weights.append(1.0 if path_cost == "moves" else math.sqrt(sum(c != 0 for c in m)))
    graph = csr_matrix((weights, (rows, cols)), shape=(walkable.size, walkable.size))
    return dijkstra(graph, directed=True, indices=np.ravel_multi_index(source, shape))


def assert_legal_path(path, walkable, moves, start, goal, corner_cutting):
    assert_valid_path(path, walkable, moves, start, goal)
    if not corner_cutting:
        assert all(box_is_free(walkable, tuple(u), tuple(v)) for u, v in zip(path[:-1], path[1:], strict=True))


@pytest.mark.parametrize("path_cost, corner_cutting, moves_name", [
    ("octile", False, "moore26"), ("octile", True, "moore26"), ("moves", False, "moore26"),
    ("octile", False, "paper12"), ("moves", False, "edge18"), ("octile", True, "face6")])
def test_cost_models_match_a_plain_reference_on_random_grids(path_cost, corner_cutting, moves_name):
    rng = np.random.default_rng(zlib.crc32(f"{path_cost} {corner_cutting} {moves_name}".encode()))
    moves = MOVES[moves_name]
    checked = unreachable = 0
    for i in range(30):
        shape = tuple(int(s) for s in rng.integers(3, 8, size=3))
        walkable = rng.random(shape) > rng.uniform(0.05, 0.6)
        start, goal = (tuple(int(c) for c in rng.integers(0, shape)) for _ in range(2))  # anywhere, both ways
        if i % 5 == 0:  # a wall across the map between them: unreachable whatever the move rule
            start, goal = (0, *start[1:]), (shape[0] - 1, *goal[1:])
            walkable[1] = False
        walkable[start] = walkable[goal] = True
        expected = reference_costs(walkable, moves, path_cost, corner_cutting, start)[np.ravel_multi_index(goal, shape)]
        planner = VoxelPlanner(walkable, moves, path_cost, corner_cutting)
        for algorithm in ("astar", "dijkstra"):
            result = planner.search(start, goal, algorithm)
            if np.isinf(expected):
                assert result is None
                unreachable += algorithm == "astar"
                continue
            assert result.cost == pytest.approx(expected, rel=1e-9, abs=1e-9)
            assert path_cost_of(result.path, path_cost) == pytest.approx(expected, rel=1e-9, abs=1e-9)
            assert_legal_path(result.path, walkable, moves, start, goal, corner_cutting)
            checked += 1
    assert checked > 25 and unreachable > 0


def test_corner_cutting_by_hand():
    # A 2x2x1 square with (1,0,0) blocked: the diagonal (0,0,0) -> (1,1,0) cuts its corner.
    square = np.ones((2, 2, 1), bool)
    square[1, 0, 0] = False
    moves = MOVES["moore26"]
    cut = VoxelPlanner(square, moves, "octile", corner_cutting=True).search((0, 0, 0), (1, 1, 0))
    assert cut.cost == pytest.approx(math.sqrt(2)) and len(cut.path) == 2
    around = VoxelPlanner(square, moves, "octile", corner_cutting=False).search((0, 0, 0), (1, 1, 0))
    assert around.cost == pytest.approx(2.0)
    assert [tuple(p) for p in around.path] == [(0, 0, 0), (0, 1, 0), (1, 1, 0)]
    # A 2x2x2 cube with (1,0,0) blocked: the 3-D diagonal is illegal; best is the free planar diagonal
    # (0,0,0) -> (0,1,1) (its box avoids x = 1), then the face move to (1,1,1): sqrt(2) + 1.
    cube = np.ones((2, 2, 2), bool)
    cube[1, 0, 0] = False
    around = VoxelPlanner(cube, moves, "octile", corner_cutting=False).search((0, 0, 0), (1, 1, 1))
    assert around.cost == pytest.approx(math.sqrt(2) + 1)
    assert [tuple(p) for p in around.path] == [(0, 0, 0), (0, 1, 1), (1, 1, 1)]
    assert VoxelPlanner(cube, moves, "octile", corner_cutting=True).search((0, 0, 0), (1, 1, 1)).cost \
        == pytest.approx(math.sqrt(3))
    # Under the paper's unit cost the same detour is 2 moves; with corner cutting 1.
    assert VoxelPlanner(cube, moves, "moves", corner_cutting=False).search((0, 0, 0), (1, 1, 1)).cost == 2
    # Both diagonal neighbours of an edge blocked (a "pinch"): no path without corner cutting.
    pinch = np.ones((2, 2, 1), bool)
    pinch[1, 0, 0] = pinch[0, 1, 0] = False
    assert VoxelPlanner(pinch, moves, "octile", corner_cutting=False).search((0, 0, 0), (1, 1, 0)) is None
    assert VoxelPlanner(pinch, moves, "octile", corner_cutting=True).search((0, 0, 0), (1, 1, 0)) is not None
    # Outside the map is blocked: nothing to cut at the border, a free map needs the straight diagonal only.
    free = np.ones((5, 5, 5), bool)
    straight = VoxelPlanner(free, moves, "octile", False).search((0, 0, 0), (4, 4, 4))
    assert straight.cost == pytest.approx(4 * math.sqrt(3))


@pytest.mark.parametrize("path_cost, moves_name", [("octile", "moore26"), ("moves", "moore26"),
                                                   ("moves", "paper12"), ("octile", "paper12")])
def test_heuristic_is_admissible_and_consistent(path_cost, moves_name):
    rng = np.random.default_rng(11)
    moves = MOVES[moves_name]
    costs = [1.0 if path_cost == "moves" else math.sqrt(int((m != 0).sum())) for m in moves]
    for corner_cutting in (True, False):
        walkable = rng.random((6, 5, 7)) > 0.25
        goal = tuple(int(c) for c in np.argwhere(walkable)[rng.integers(walkable.sum())])
        # the move sets are symmetric, so distances to the goal are distances from it
        to_goal = reference_costs(walkable, moves, path_cost, corner_cutting, goal).reshape(walkable.shape)
        for u in map(tuple, np.argwhere(walkable)):
            h = heuristic(u, goal, moves, path_cost)
            assert h <= to_goal[u] + 1e-9  # admissible
            for m, c in zip(moves, costs, strict=True):
                v = tuple(int(a + b) for a, b in zip(u, m, strict=True))
                if all(0 <= x < s for x, s in zip(v, walkable.shape, strict=True)):
                    assert h <= c + heuristic(v, goal, moves, path_cost) + 1e-9  # consistent
    d = (3, -7, 5)  # sorted |d| = 7, 5, 3: 3 sqrt(3) + 2 sqrt(2) + 2, by hand
    assert heuristic((0, 0, 0), d, MOVES["moore26"], "octile") == pytest.approx(3 * math.sqrt(3) + 2 * math.sqrt(2) + 2)
    assert heuristic((0, 0, 0), d, MOVES["moore26"], "moves") == 7
    assert heuristic((0, 0, 0), d, MOVES["face6"], "moves") == 15


@pytest.mark.parametrize("path_cost, corner_cutting", list(itertools.product(("octile", "moves"), (False, True))))
def test_landmarks_keep_lengths_exact_and_the_bound_admissible(path_cost, corner_cutting):
    rng = np.random.default_rng(zlib.crc32(f"landmarks {path_cost} {corner_cutting}".encode()))
    moves = MOVES["moore26"]
    checked = tighter = 0
    for _ in range(12):
        shape = tuple(int(s) for s in rng.integers(4, 10, size=3))
        walkable = rng.random(shape) > rng.uniform(0.1, 0.45)
        planner = VoxelPlanner(walkable, moves, path_cost, corner_cutting, landmarks=int(rng.integers(1, 5)))
        plain = VoxelPlanner(walkable, moves, path_cost, corner_cutting)
        free = np.argwhere(walkable)
        for goal in map(tuple, free[rng.choice(len(free), size=min(4, len(free)), replace=False)]):
            goal = tuple(int(c) for c in goal)
            to_goal = reference_costs(walkable, moves, path_cost, corner_cutting, goal).reshape(shape)
            for start in map(tuple, free[rng.choice(len(free), size=min(6, len(free)), replace=False)]):
                start = tuple(int(c) for c in start)
                h = planner.heuristic(start, goal)
                assert h <= to_goal[start] + 1e-9  # admissible (the graph is symmetric: costs from = costs to)
                tighter += h > plain.heuristic(start, goal) + 1e-6
                result = planner.search(start, goal)
                if np.isinf(to_goal[start]):
                    assert result is None
                    continue
                assert result.cost == pytest.approx(to_goal[start], rel=1e-9, abs=1e-9)
                assert_legal_path(result.path, walkable, moves, start, goal, corner_cutting)
                checked += 1
            for landmark in map(tuple, planner.landmarks):  # the bound is exact from a landmark
                if np.isfinite(to_goal[landmark]):
                    # exact but for the margin that keeps the float32 bound below the true cost
                    assert planner.heuristic(landmark, goal) == pytest.approx(to_goal[landmark], abs=1e-5)
    # unit cost with corner cutting: the Chebyshev bound is all but exact on grids this small and open
    assert checked > 100 and (tighter > 0 or (path_cost, corner_cutting) == ("moves", True))


def test_landmarks_settle_fewer_voxels_behind_a_wall():
    # A wall across the map with one hole at its far end: the octile bound sees through the wall, the
    # landmark bound (a landmark lies in a corner, behind the goal) counts the detour.
    walkable = np.ones((30, 30, 3), bool)
    walkable[15, :29] = False
    moves = MOVES["moore26"]
    plain = VoxelPlanner(walkable, moves, "octile", corner_cutting=False).search((5, 2, 1), (25, 2, 1))
    alt = VoxelPlanner(walkable, moves, "octile", corner_cutting=False, landmarks=4).search((5, 2, 1), (25, 2, 1))
    assert alt.cost == pytest.approx(plain.cost)
    assert alt.expanded < plain.expanded / 2


def test_bad_landmark_requests():
    free = np.ones((3, 3, 3), bool)
    with pytest.raises(PlannerError, match="landmarks=-1 must be an integer >= 0"):
        VoxelPlanner(free, MOVES["face6"], landmarks=-1)
    with pytest.raises(PlannerError, match="symmetric move set"):
        VoxelPlanner(free, np.array([[1, 0, 0], [0, 1, 0]]), landmarks=2)
    assert VoxelPlanner(~free, MOVES["face6"], landmarks=2).search((0, 0, 0), (1, 1, 1)) is None  # nothing free


def test_one_planner_answers_many_queries_like_fresh_ones():
    rng = np.random.default_rng(5)
    walkable = rng.random((9, 8, 7)) > 0.3
    moves = MOVES["moore26"]
    planner = VoxelPlanner(walkable, moves, "octile", corner_cutting=False)
    free = np.argwhere(walkable)
    for i in range(40):
        start, goal = (tuple(int(c) for c in free[rng.integers(len(free))]) for _ in range(2))
        algorithm = ("astar", "dijkstra")[i % 2]
        reused = planner.search(start, goal, algorithm)
        fresh = VoxelPlanner(walkable, moves, "octile", corner_cutting=False).search(start, goal, algorithm)
        assert (reused is None) == (fresh is None)
        if fresh is not None:
            assert reused.cost == fresh.cost
            np.testing.assert_array_equal(reused.path, fresh.path)


def test_a_map_that_does_not_fit_memory_is_refused_before_allocating(monkeypatch):
    monkeypatch.setattr(pathfinding.planner, "available_memory", lambda: 10 * 2**20)
    walkable = np.ones((200, 200, 200), bool)  # 8 M voxels: about 0.12 GiB of workspace
    with pytest.raises(PlannerError, match=r"planning on the 200x200x200 map needs 0\.12 GiB \(16 bytes per voxel\) "
                                           r"but 0\.01 GiB of memory is available"):
        VoxelPlanner(walkable, MOVES["moore26"])
    with pytest.raises(PlannerError, match=r"needs 0\.22 GiB \(28 bytes per voxel with 3 landmarks\)"):
        VoxelPlanner(walkable, MOVES["moore26"], landmarks=3)
    assert pathfinding.planner_bytes((200, 200, 200)) == 202**3 * pathfinding.BYTES_PER_VOXEL + 2**12 * 20
    assert pathfinding.planner_bytes((200, 200, 200), 3) == 202**3 * (pathfinding.BYTES_PER_VOXEL + 3 * 4) + 2**12 * 20
    assert issubclass(PlannerError, ConfigError)  # so every entry point reports it in one line, exit 2


def test_bad_planner_requests():
    free = np.ones((3, 3, 3), bool)
    with pytest.raises(PlannerError, match=r"data.path_cost='euclid' is not allowed; choose one of moves, octile"):
        VoxelPlanner(free, MOVES["face6"], "euclid")
    with pytest.raises(PlannerError, match=r"goal \[3, 0, 0\] must be three integer coordinates inside the 3x3x3"):
        VoxelPlanner(free, MOVES["face6"]).search((0, 0, 0), (3, 0, 0))
    with pytest.raises(PlannerError, match="moves must be"):
        VoxelPlanner(free, np.array([[2, 0, 0]]))
    assert VoxelPlanner(free, MOVES["face6"]).search((1, 1, 1), (1, 1, 1)).cost == 0


def test_data_config_keys_reach_the_planned_paths():
    data = DataConfig(size=[7, 6, 5], num_maps=6, path_cost="octile", corner_cutting=False, max_obstacles=10)
    env = EnvConfig(num_particles=2, moves="moore26")
    maps = dataset.generate(data, env)
    goal = (6, 5, 4)
    for grid, path, length in zip(maps.obstacles, maps.paths, maps.path_lengths, strict=True):
        path = path[:length].astype(np.int64)
        costs = reference_costs(~grid, MOVES["moore26"], "octile", False, (0, 0, 0))
        expected = costs[np.ravel_multi_index(goal, grid.shape)]
        assert path_cost_of(path, "octile") == pytest.approx(expected)
        assert_legal_path(path, ~grid, MOVES["moore26"], (0, 0, 0), goal, corner_cutting=False)
    with pytest.raises(ConfigError, match="data.path_cost='steps' is not allowed"):
        validate(Config(data=DataConfig(path_cost="steps")))


@pytest.mark.slow
def test_a_warframe_sized_map_plans_whole():
    """74 M voxels (the largest public Warframe map has 67 M; about 1 GiB of workspace): voxel ids past 2**26
    and strides of 176,400 voxels, on queries whose answer is known by hand."""
    walkable = np.ones((420, 420, 420), bool)
    walkable[200] = False
    walkable[200, 180:240, 180:240] = True  # a window in a wall across the map
    planner = VoxelPlanner(walkable, MOVES["moore26"], "octile", corner_cutting=False)
    for start, goal in (((0, 0, 0), (419, 419, 419)), ((419, 0, 0), (0, 419, 419))):
        result = planner.search(start, goal)
        assert result.cost == pytest.approx(419 * math.sqrt(3), rel=1e-9)  # the straight diagonal, via the window
        crossing = result.path[result.path[:, 0] == 200]
        assert len(crossing) == 1 and (180 <= crossing[0, 1:]).all() and (crossing[0, 1:] < 240).all()
    # Either side of the wall's solid part: to the window's corner (y, z >= 180 before any move that changes
    # x, since its box reaches x = 200 at the start's y, z), face moves through, and back: 360 sqrt(2) + 2.
    detour = planner.search((199, 0, 0), (201, 0, 0))
    assert detour.cost == pytest.approx(360 * math.sqrt(2) + 2, rel=1e-9)


@pytest.mark.parametrize("corner_cutting", [False, True])
def test_jump_point_search_matches_the_plain_reference(corner_cutting):
    """JPS against scipy on independently built graphs: random clutter of every density, boxes in open space
    (long jumps, the forced neighbours at box edges), start and goal anywhere; every path legal voxel by voxel."""
    rng = np.random.default_rng(zlib.crc32(f"jps {corner_cutting}".encode()))
    moves = MOVES["moore26"]
    checked = unreachable = 0
    for i in range(40):
        shape = tuple(int(s) for s in rng.integers(3, 12, size=3))
        if i % 2:
            walkable = rng.random(shape) > rng.uniform(0.0, 0.6)
        else:
            walkable = np.ones(shape, bool)
            for _ in range(int(rng.integers(1, 8))):
                lo = rng.integers(0, shape)
                hi = lo + rng.integers(1, 6, size=3)
                walkable[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = False
        if i % 5 == 4:  # a wall across the map: pairs on its two sides are unreachable whatever the move rule
            walkable[shape[0] // 2] = False
        planner = VoxelPlanner(walkable, moves, "octile", corner_cutting)
        free = np.argwhere(walkable)
        if len(free) < 2:
            continue
        for start in map(tuple, free[rng.choice(len(free), size=min(3, len(free)), replace=False)]):
            start = tuple(int(c) for c in start)
            costs = reference_costs(walkable, moves, "octile", corner_cutting, start).reshape(shape)
            for goal in map(tuple, free[rng.choice(len(free), size=min(8, len(free)), replace=False)]):
                goal = tuple(int(c) for c in goal)
                result = planner.search(start, goal, "jps")
                if np.isinf(costs[goal]):
                    assert result is None
                    unreachable += 1
                    continue
                assert result.cost == pytest.approx(costs[goal], rel=1e-9, abs=1e-9)
                assert path_cost_of(result.path, "octile") == pytest.approx(costs[goal], rel=1e-9, abs=1e-9)
                assert_legal_path(result.path, walkable, moves, start, goal, corner_cutting)
                checked += 1
    assert checked > 500 and unreachable > 0


def test_jump_points_in_free_space_are_the_components():
    """In a free neighbourhood the local rule keeps exactly the components of the arrival direction (1, 3 or 7
    of them): the natural successors of diagonal-first order, which the jumps are built on."""
    for corner_cutting in (False, True):
        natural, _, _, ndim, cube_box = pathfinding.jps_tables._jps_tables(corner_cutting)
        direction_cost = pathfinding.costs._AXIS_COSTS[ndim]
        for d in range(27):
            if d == 13:
                continue
            mask = pathfinding.jps_tables._jps_mask((1 << 27) - 1, d, natural, direction_cost, cube_box)
            offset = pathfinding.grid._NEIGHBOURHOOD[d]
            kept = {tuple(pathfinding.grid._NEIGHBOURHOOD[e]) for e in range(27) if mask >> e & 1}
            components = {c for c in itertools.product(*[(0, o) if o else (0,) for o in offset]) if any(c)}
            assert kept == components and len(kept) == 2 ** int(ndim[d]) - 1


def test_jump_point_search_settles_few_points_and_shares_the_workspace():
    walkable = np.ones((40, 40, 40), bool)
    walkable[20, 5:35, 5:35] = False  # a slab to go around
    moves = MOVES["moore26"]
    planner = VoxelPlanner(walkable, moves, "octile", corner_cutting=False)
    rng = np.random.default_rng(2)
    free = np.argwhere(walkable)
    for i in range(30):  # interleaved with A* on the same workspace, each equal to a fresh planner's answer
        start, goal = (tuple(int(c) for c in free[rng.integers(len(free))]) for _ in range(2))
        algorithm = ("jps", "astar")[i % 2]
        fresh = VoxelPlanner(walkable, moves, "octile", corner_cutting=False).search(start, goal, algorithm)
        assert planner.search(start, goal, algorithm).cost == fresh.cost
    astar = planner.search((2, 20, 20), (38, 20, 20), "astar")
    jps = planner.search((2, 20, 20), (38, 20, 20), "jps")
    assert jps.cost == pytest.approx(astar.cost) and jps.expanded * 10 < astar.expanded


def test_bad_jump_point_requests():
    free = np.ones((3, 3, 3), bool)
    with pytest.raises(PlannerError, match="planner 'jps' needs the 26 moves and path_cost 'octile'"):
        VoxelPlanner(free, MOVES["moore26"], "moves").search((0, 0, 0), (2, 2, 2), "jps")
    with pytest.raises(PlannerError, match="got 6 moves"):
        VoxelPlanner(free, MOVES["face6"], "octile").search((0, 0, 0), (2, 2, 2), "jps")
    assert VoxelPlanner(free, MOVES["moore26"], "octile").search((1, 1, 1), (1, 1, 1), "jps").cost == 0
    blocked = free.copy()
    blocked[1] = False
    assert VoxelPlanner(blocked, MOVES["moore26"], "octile").search((0, 0, 0), (2, 2, 2), "jps") is None
