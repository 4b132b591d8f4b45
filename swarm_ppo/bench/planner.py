"""`python -m swarm_ppo.bench planner`: A*/Dijkstra per scenario on a large voxel map (tiled, boxed), then
ours beside scipy's `csgraph.dijkstra` on the same graph, on a cube of the map where scipy's graph fits in memory.
"""

from __future__ import annotations

import argparse
import math
import resource
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from swarm_ppo.core.moves import move_set
from swarm_ppo.evaluation.timing import machine
from swarm_ppo.maps.scenarios import percentile_ms
from swarm_ppo.maps.volumes import MapFileError, load_volume
from swarm_ppo.planning.pathfinding import PATH_COSTS, PLANNERS, VoxelPlanner, move_costs, planner_bytes


def csgraph_of(walkable: np.ndarray, moves: np.ndarray, path_cost: str = "moves", corner_cutting: bool = True):
    """The move graph of a (X, Y, Z) walkable grid as a scipy CSR matrix (node ids: np.ravel_multi_index),
    built with NumPy slicing, independently of the planner: an edge u -> u + m when u + m lies inside the
    map and is walkable, and, without corner cutting, every voxel of the box spanned by u and u + m is."""
    from scipy.sparse import coo_matrix

    shape = np.array(walkable.shape)
    ids = np.arange(walkable.size, dtype=np.int64).reshape(walkable.shape)
    rows, cols, data = [], [], []
    for m, cost in zip(moves, move_costs(moves, path_cost), strict=True):
        lo, hi = np.maximum(0, -m), shape - np.maximum(0, m)  # u ranges over [lo, hi) so that u + m is inside
        if (hi <= lo).any():
            continue
        corners = [np.array(o) for o in np.ndindex(*(abs(m) + 1))]  # box offsets, as |component| steps
        legal = np.ones(tuple(hi - lo), bool)
        for o in corners if not corner_cutting else [np.zeros(3, int), np.abs(m)]:
            shift = o * np.sign(m)
            legal &= walkable[tuple(slice(a + s, b + s) for a, b, s in zip(lo, hi, shift, strict=True))]
        u = ids[tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))][legal]
        rows.append(u)
        cols.append(u + int(m @ np.array([shape[1] * shape[2], shape[2], 1])))
        data.append(np.full(len(u), cost))
    return coo_matrix((np.concatenate(data), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(walkable.size, walkable.size)).tocsr()


def random_pairs(walkable: np.ndarray, count: int, seed: int) -> np.ndarray:
    """(count, 6) start/goal pairs drawn uniformly from the largest face-connected free region.

    Face-connected is exactly reachable here: a legal diagonal move's box holds a face-connected path
    between its ends, so no pair drawn this way is unreachable under either move rule."""
    from scipy import ndimage

    labels, found = ndimage.label(walkable)  # the default structure connects faces only
    if not found:
        raise MapFileError("the map has no free voxel to draw scenarios from")
    flat = labels.ravel()
    sizes = np.bincount(flat)
    largest = sizes[1:].argmax() + 1
    rng = np.random.default_rng(seed)
    picks = np.empty(0, np.int64)
    while len(picks) < 2 * count:  # rejection sampling: no list of every voxel of the region on a large map
        draw = rng.integers(0, flat.size, size=4 * count * flat.size // sizes[largest])
        picks = np.concatenate([picks, draw[flat[draw] == largest]])
    picks = picks[: 2 * count].reshape(count, 2)
    return np.concatenate([np.stack(np.unravel_index(picks[:, k], walkable.shape), 1) for k in (0, 1)], 1)


def random_boxes(shape, fraction: float, max_side: int, seed: int) -> np.ndarray:
    """(X, Y, Z) bool: random axis-aligned boxes of sides 1..max_side, added until `fraction` of voxels is
    blocked (a synthetic map with walls, pillars and slabs at every scale up to max_side)."""
    rng = np.random.default_rng(seed)
    volume = np.zeros(shape, bool)
    target, blocked = fraction * volume.size, 0
    while blocked < target:
        for _ in range(256):
            side = rng.integers(1, max_side + 1, size=3)
            corner = rng.integers(0, np.maximum(1, np.array(shape) - side + 1))
            volume[tuple(slice(c, c + s) for c, s in zip(corner, side, strict=True))] = True
        blocked = int(np.count_nonzero(volume))
    return volume


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--map", default=str(Path(__file__).resolve().parents[2] / "tests/data/Simple.3dmap"),
                        help="a .3dmap or .npy map (default: the benchmark's Simple.3dmap, as copied into tests/data)")
    parser.add_argument("--tile", type=int, nargs=3, default=[1, 1, 1], metavar=("TX", "TY", "TZ"),
                        help="repeat the map this many times along x, y, z")
    parser.add_argument("--boxes", type=float, default=0.0, metavar="FRACTION",
                        help="then block random boxes until this fraction of the voxels is blocked")
    parser.add_argument("--box-side", type=int, default=24, help="largest side of a random box, voxels")
    parser.add_argument("--scenarios", type=int, default=200, help="random start/goal pairs on the whole map")
    parser.add_argument("--scipy-side", type=int, default=64,
                        help="ours and scipy side by side on the map's cube of this side at (0,0,0)")
    parser.add_argument("--scipy-scenarios", type=int, default=200, help="random pairs on that cube")
    parser.add_argument("--planner", choices=PLANNERS, default="astar")
    parser.add_argument("--beside", choices=PLANNERS, action="append", default=[], metavar="PLANNER",
                        help="also this planner on the whole map, taking turns with --planner on each scenario "
                             "(repeatable; e.g. --planner jps --beside astar)")
    parser.add_argument("--landmarks", type=int, default=0, metavar="K",
                        help="also A* with K landmarks (ALT) on the whole map, beside plain A* in the same run")
    parser.add_argument("--path-cost", choices=PATH_COSTS, default="octile")
    parser.add_argument("--corner-cutting", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--load-check", action="store_true",
                        help="also write the map as a .3dmap file and time reading it: ours vs np.loadtxt")


def _time_ours(planner: VoxelPlanner, pairs: np.ndarray, algorithm: str, desc: str | None):
    seconds, costs, expanded = [], [], []
    for row in tqdm(pairs, desc=desc, unit="scen", file=sys.stderr, disable=desc is None):
        start, goal = tuple(int(c) for c in row[:3]), tuple(int(c) for c in row[3:])
        t = time.perf_counter()
        result = planner.search(start, goal, algorithm)
        seconds.append(time.perf_counter() - t)
        costs.append(math.inf if result is None else result.cost)
        expanded.append(0 if result is None else result.expanded)
    return np.array(seconds), np.array(costs), np.array(expanded)


def _whole_map(planners: list[tuple[VoxelPlanner, str]], pairs: np.ndarray) -> list[tuple[dict, np.ndarray]]:
    """Per (planner, algorithm): its summary and costs. The planners take turns on each scenario, so that
    load from other processes falls on all of them alike."""
    for planner, algorithm in planners:
        planner.search(tuple(pairs[0, :3]), tuple(pairs[0, :3]), algorithm)  # load the compiled search
    runs = [([], [], []) for _ in planners]
    for row in tqdm(pairs, desc="whole map", unit="scen", file=sys.stderr):
        for (planner, algorithm), run in zip(planners, runs, strict=True):
            for part, value in zip(run, _time_ours(planner, row[None], algorithm, None), strict=True):
                part.append(value[0])
    out = []
    for seconds, costs, expanded in (map(np.array, run) for run in runs):
        out.append(({"scenarios": len(pairs), **_summary(seconds),
                     "path_cost_median": round(float(np.median(costs)), 3),
                     "path_cost_max": round(float(costs.max()), 3), "expanded_median": int(np.median(expanded)),
                     "expanded_p95": int(np.percentile(expanded, 95)), "expanded_max": int(expanded.max()),
                     "unsolved": int(np.isinf(costs).sum())}, costs))
    return out


def _summary(seconds: np.ndarray) -> dict:
    return {"median_ms": percentile_ms(seconds, 50), "p95_ms": percentile_ms(seconds, 95),
            "max_ms": percentile_ms(seconds, 100)}


def _time_loading(volume: np.ndarray, repeats: int = 3) -> dict:
    """Median seconds to read `volume` back from a .3dmap file: `load_volume` vs np.loadtxt plus indexing."""
    import tempfile

    from swarm_ppo.maps.volumes import save_3dmap

    with tempfile.TemporaryDirectory() as tmp:
        path = save_3dmap(volume, Path(tmp) / "bench.3dmap")

        def loadtxt():
            voxels = np.loadtxt(path, skiprows=1, dtype=np.int64, ndmin=2)
            grid = np.zeros(volume.shape, bool)
            grid[voxels[:, 0], voxels[:, 1], voxels[:, 2]] = True
            return grid

        times: dict[str, list[float]] = {"ours": [], "loadtxt": []}
        for _ in range(repeats):  # alternating, so that load from other processes falls on both alike
            for name, read in (("ours", lambda: load_volume(path)), ("loadtxt", loadtxt)):
                t = time.perf_counter()
                grid = read()
                times[name].append(time.perf_counter() - t)
                if not np.array_equal(grid, volume):
                    raise AssertionError(f"{name} read back a different map")
        size = path.stat().st_size
    ours, loadtxt_s = np.median(times["ours"]), np.median(times["loadtxt"])
    return {"file_mb": round(size / 1e6, 1), "blocked_voxels": int(np.count_nonzero(volume)),
            "ours_s": round(float(ours), 4), "loadtxt_s": round(float(loadtxt_s), 4),
            "ours_over_loadtxt": round(float(ours / loadtxt_s), 3)}


def bench(args) -> dict:
    """Per-scenario search times on the whole (tiled, boxed) map, then ours beside scipy on a cube of it."""
    from scipy.sparse.csgraph import dijkstra

    if min(args.tile) < 1 or not 0 <= args.boxes < 1 or args.box_side < 1 or args.scipy_side < 2 or args.landmarks < 0:
        raise ValueError("--tile must be >= 1, --boxes in [0, 1), --box-side >= 1, --scipy-side >= 2 and "
                         "--landmarks >= 0")
    volume = np.tile(load_volume(args.map), args.tile)
    if args.boxes:
        volume |= random_boxes(volume.shape, args.boxes, args.box_side, args.seed)
    walkable = ~volume
    moves = move_set("moore26")
    rule = {"planner": args.planner, "path_cost": args.path_cost, "corner_cutting": args.corner_cutting,
            "moves": "moore26"}
    out = {"benchmark": "planner", "machine": machine(), **rule, "map": args.map,
           "tile": args.tile, "boxes": args.boxes, "box_side": args.box_side, "seed": args.seed,
           "map_shape": list(volume.shape), "voxels": int(volume.size),
           "blocked_fraction": round(float(volume.mean()), 4)}
    if args.load_check:
        out["load"] = _time_loading(volume)
    del volume
    pairs = random_pairs(walkable, args.scenarios, args.seed)
    t0 = time.perf_counter()
    planner = VoxelPlanner(walkable, moves, args.path_cost, args.corner_cutting)
    out["planner_setup_s"] = round(time.perf_counter() - t0, 4)
    if "jps" in [args.planner, *args.beside]:
        VoxelPlanner(np.ones((3, 3, 3), bool), moves, args.path_cost, args.corner_cutting).prepare_jps()  # compile
        t0 = time.perf_counter()
        planner.prepare_jps()
        out["jps_setup_s"] = round(time.perf_counter() - t0, 2)
    planners = [(planner, args.planner)] + [(planner, other) for other in args.beside]
    if args.landmarks:  # A* with landmark bounds beside it, on the same scenarios
        t0 = time.perf_counter()
        planners.append((VoxelPlanner(walkable, moves, args.path_cost, args.corner_cutting, landmarks=args.landmarks),
                         "astar"))
        setup_s = time.perf_counter() - t0
    (out["whole_map"], costs), *alt = _whole_map(planners, pairs)
    out["huge_pages_gib"] = _huge_pages_gib()  # of the whole-map workspace, still in memory
    for other, (summary, other_costs) in zip(args.beside, alt, strict=False):
        out[f"whole_map_{other}"] = {**summary,  # both optimal: their costs agree
                                     "max_abs_cost_difference": float(np.abs(other_costs - costs).max())}
    if args.landmarks:
        out["whole_map_landmarks"], alt_costs = alt[len(args.beside)]
        out["whole_map_landmarks"].update(
            landmarks=args.landmarks, setup_s=round(setup_s, 2),
            field_gib=round((planner_bytes(walkable.shape, args.landmarks) - planner_bytes(walkable.shape)) / 2**30, 3),
            max_abs_cost_difference_vs_plain=float(np.abs(alt_costs - costs).max()))  # both optimal
    del planner, planners
    # scipy needs the whole graph as a sparse matrix (about 26 edges x 12 bytes per voxel): a cube of the map,
    # at its origin (the first tile holds the original map's obstacles).
    side = np.minimum(args.scipy_side, walkable.shape)
    cube = np.ascontiguousarray(walkable[: side[0], : side[1], : side[2]])
    cube_pairs = random_pairs(cube, args.scipy_scenarios, args.seed + 1)
    t0 = time.perf_counter()
    graph = csgraph_of(cube, moves, args.path_cost, args.corner_cutting)
    build_s = time.perf_counter() - t0
    cube_planner = VoxelPlanner(cube, moves, args.path_cost, args.corner_cutting)
    ours_s, ours_cost, _ = _time_ours(cube_planner, cube_pairs, args.planner, f"cube, ours ({args.planner})")
    # our Dijkstra too: the same algorithm as scipy's, though ours stops at the goal and scipy's cannot
    dijkstra_s, dijkstra_cost, _ = _time_ours(cube_planner, cube_pairs, "dijkstra", "cube, ours (dijkstra)")
    scipy_s, scipy_cost = [], []
    for row in tqdm(cube_pairs, desc="cube, scipy", unit="scen", file=sys.stderr):
        s, g = np.ravel_multi_index(tuple(row[:3]), cube.shape), np.ravel_multi_index(tuple(row[3:]), cube.shape)
        t = time.perf_counter()
        dist = dijkstra(graph, directed=True, indices=int(s))  # single source; scipy has no early exit at a goal
        scipy_s.append(time.perf_counter() - t)
        scipy_cost.append(dist[g])
    scipy_s, scipy_cost = np.array(scipy_s), np.array(scipy_cost)
    ours_summary, scipy_summary = _summary(ours_s), _summary(scipy_s)
    out["cube"] = {"shape": [int(s) for s in side], "origin": [0, 0, 0], "voxels": int(cube.size),
                   "edges": int(graph.nnz), "scenarios": len(cube_pairs),
                   "ours": ours_summary, "ours_dijkstra": _summary(dijkstra_s), "scipy_dijkstra": scipy_summary,
                   "scipy_graph_build_s": round(build_s, 3),
                   "median_speedup": round(scipy_summary["median_ms"] / ours_summary["median_ms"], 1),
                   "max_abs_cost_difference": float(max(np.abs(ours_cost - scipy_cost).max(),
                                                        np.abs(dijkstra_cost - scipy_cost).max()))}
    out["peak_rss_gib"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20, 2)
    return out


def _huge_pages_gib() -> float | None:
    """GiB of this process's memory on transparent huge pages now (Linux): with the workspace on 4 KiB pages
    instead, random look-ups on a map this size miss the TLB, and the times move with it."""
    try:
        with open("/proc/self/smaps_rollup") as fh:
            for line in fh:
                if line.startswith("AnonHugePages:"):
                    return round(int(line.split()[1]) / 2**20, 2)
    except OSError:
        pass
    return None

