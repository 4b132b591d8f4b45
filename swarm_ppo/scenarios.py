"""The Moving AI 3D voxel benchmark: `python -m swarm_ppo.scenarios MAP.3dmap MAP.3dmap.3dscen [--scenarios N]`.

A `.3dscen` file (Brewer & Sturtevant, SoCS 2018) holds a line `version 1`, the map's file name, then one
scenario per line: start `x y z`, goal `x y z`, the optimal path length and its ratio to the octile
heuristic. Lengths use the benchmark's cost model: 26 moves costing 1, √2 and √3, a move legal only if every
voxel of the box its two ends span is free (no corner cutting; outside the map is blocked): our
`path_cost="octile"` with `corner_cutting=False`, the default here (docs/maps.md).

The command plans N scenarios spaced evenly through the file (all by default) with one `VoxelPlanner`,
prints one row per scenario (our optimal length beside the published one, the search time), a progress
bar on stderr, and as its last line the JSON summary
`{"scenarios", "matched", "max_rel_error", "median_ms", "p95_ms", "max_ms", ...}`, where a scenario is
matched when |ours - published| <= 1e-3 * published.

`python -m swarm_ppo.bench planner` (`bench_planner`) times the planner on a large map, beside scipy's
`csgraph.dijkstra` on the same graph where scipy's graph fits in memory.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from swarm_ppo.atomic import strict_json
from swarm_ppo.config import ConfigError
from swarm_ppo.dataset import DatasetError
from swarm_ppo.moves import MOVES, move_set
from swarm_ppo.pathfinding import PATH_COSTS, PLANNERS, VoxelPlanner, move_costs
from swarm_ppo.realmaps import MapFileError, load_volume

MATCH_TOLERANCE = 1e-3  # relative: |ours - published| <= 1e-3 * published


@dataclass
class ScenarioFile:
    map_name: str  # the map file named on the file's second line
    points: np.ndarray  # (N, 6) int64 start x y z, goal x y z
    lengths: np.ndarray  # (N,) float64 published optimal lengths
    lines: np.ndarray  # (N,) int64 line of each scenario in the file, for messages


def load_scenarios(path: str | Path) -> ScenarioFile:
    """Read a .3dscen file; a file that does not parse raises MapFileError `file:line: why`."""
    path = Path(path)
    if not path.is_file():
        raise MapFileError(f"{path}: no such file")
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError:
        raise MapFileError(f"{path}: not a text file") from None
    numbered = [(n, line.split()) for n, line in enumerate(lines, 1) if line.strip()]
    if len(numbered) < 2 or numbered[0][1][0] != "version" or len(numbered[0][1]) != 2 or len(numbered[1][1]) != 1:
        n = numbered[min(1, len(numbered) - 1)][0] if numbered else 1
        raise MapFileError(f"{path}:{n}: expected a line 'version 1', then the map's file name, then one scenario "
                           "'sx sy sz gx gy gz length ratio' per line")
    points, lengths, where = [], [], []
    for n, fields in numbered[2:]:
        try:
            if len(fields) != 8:
                raise ValueError
            point = [int(f) for f in fields[:6]]
            length = float(fields[6])
            float(fields[7])
        except ValueError:
            raise MapFileError(f"{path}:{n}: expected 'sx sy sz gx gy gz length ratio' (six integers, two numbers), "
                               f"got {' '.join(fields)!r}") from None
        if not math.isfinite(length) or length < 0:
            raise MapFileError(f"{path}:{n}: the length {fields[6]} must be a finite number >= 0")
        points.append(point)
        lengths.append(length)
        where.append(n)
    return ScenarioFile(numbered[1][1][0], np.array(points, np.int64).reshape(-1, 6), np.array(lengths),
                        np.array(where, np.int64))


def evenly_spaced(total: int, count: int | None) -> np.ndarray:
    """`count` distinct indices spread evenly over range(total) (all of them when count is None)."""
    if count is None or count >= total:
        return np.arange(total)
    return np.arange(count) * total // count


def check_points(scen: ScenarioFile, walkable: np.ndarray, path: str | Path) -> None:
    """Every scenario's start and goal lie inside the map and are free; else MapFileError naming the line."""
    shape = np.array(walkable.shape)
    for row, n in zip(scen.points, scen.lines, strict=True):
        for name, p in (("start", row[:3]), ("goal", row[3:])):
            if (p < 0).any() or (p >= shape).any():
                raise MapFileError(f"{path}:{n}: {name} {tuple(int(c) for c in p)} lies outside the "
                                   f"{'x'.join(map(str, shape))} map")
            if not walkable[tuple(p)]:
                raise MapFileError(f"{path}:{n}: {name} {tuple(int(c) for c in p)} is blocked in the map; is this "
                                   "the scenario file of another map?")


def percentile_ms(seconds: list[float] | np.ndarray, q: float) -> float:
    return round(float(np.percentile(np.asarray(seconds) * 1e3, q)), 4) if len(seconds) else math.nan


def run(map_path: str | Path, scen_path: str | Path, count: int | None = None, planner: str = "astar",
        path_cost: str = "octile", corner_cutting: bool = False, moves: str = "moore26", out=None,
        progress: bool = True) -> dict:
    """Plan the scenarios, print a row each to `out` (stdout), and return the summary (printed last)."""
    out = out or sys.stdout
    volume = load_volume(map_path)
    scen = load_scenarios(scen_path)
    if scen.map_name != Path(map_path).name:
        print(f"warning: {scen_path} names the map {scen.map_name!r}, not {Path(map_path).name!r}", file=sys.stderr)
    walkable = ~volume
    chosen = evenly_spaced(len(scen.lengths), count)
    scen = ScenarioFile(scen.map_name, scen.points[chosen], scen.lengths[chosen], scen.lines[chosen])
    check_points(scen, walkable, scen_path)
    t0 = time.perf_counter()
    voxel_planner = VoxelPlanner(walkable, move_set(moves), path_cost, corner_cutting)
    setup = time.perf_counter() - t0
    free = tuple(int(c) for c in np.unravel_index(np.argmax(walkable), walkable.shape))  # the first free voxel
    voxel_planner.search(free, free, planner)  # loads the compiled search: the first timing is a search alone
    print(f"{'line':>6}  {'start':>14}  {'goal':>14}  {'published':>12}  {'ours':>12}  {'rel. error':>10}  "
          f"{'ms':>9}", file=out)
    seconds, errors, matched, unsolved = [], [], 0, 0
    for row, published, n in tqdm(zip(scen.points, scen.lengths, scen.lines, strict=True), total=len(scen.lengths),
                                  desc="scenarios", unit="scen", disable=not progress, file=sys.stderr):
        start, goal = tuple(int(c) for c in row[:3]), tuple(int(c) for c in row[3:])
        t = time.perf_counter()
        result = voxel_planner.search(start, goal, planner)
        seconds.append(time.perf_counter() - t)
        ours = math.inf if result is None else result.cost
        unsolved += result is None
        error = abs(ours - published) / published if published > 0 else (0.0 if ours == 0 else math.inf)
        errors.append(error)
        matched += abs(ours - published) <= MATCH_TOLERANCE * published
        print(f"{n:>6}  {' '.join(map(str, start)):>14}  {' '.join(map(str, goal)):>14}  {published:>12.8f}  "
              f"{ours:>12.8f}  {error:>10.2e}  {seconds[-1] * 1e3:>9.3f}", file=out)
    max_error = max(errors, default=0.0)
    summary = {"scenarios": len(seconds), "matched": int(matched),
               "max_rel_error": max_error if math.isfinite(max_error) else None,
               "median_ms": percentile_ms(seconds, 50), "p95_ms": percentile_ms(seconds, 95),
               "max_ms": percentile_ms(seconds, 100), "unsolved": int(unsolved), "map": str(map_path),
               "map_shape": list(volume.shape), "planner": planner, "path_cost": path_cost,
               "corner_cutting": corner_cutting, "moves": moves, "setup_s": round(setup, 4)}
    print(strict_json(summary), file=out)
    return summary


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m swarm_ppo.scenarios", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("map", help="the .3dmap (or .npy) map file")
    parser.add_argument("scen", help="its .3dscen scenario file")
    parser.add_argument("--scenarios", type=int, help="plan this many, spaced evenly through the file (default: all)")
    parser.add_argument("--planner", choices=PLANNERS, default="astar")
    parser.add_argument("--path-cost", choices=PATH_COSTS, default="octile",
                        help="octile: the benchmark's 1, √2, √3 (default) | moves: 1 per move (the paper's)")
    parser.add_argument("--corner-cutting", action="store_true",
                        help="let a move pass the edge or corner of a blocked voxel (the benchmark forbids it)")
    parser.add_argument("--moves", choices=list(MOVES), default="moore26")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    args = parser.parse_args(argv)
    if args.scenarios is not None and args.scenarios < 1:
        parser.error(f"--scenarios={args.scenarios} must be >= 1")
    try:
        return run(args.map, args.scen, args.scenarios, args.planner, args.path_cost, args.corner_cutting, args.moves,
                   progress=not args.no_progress)
    except (ConfigError, DatasetError, OSError) as exc:  # MapFileError and PlannerError among them
        parser.exit(2, f"python -m swarm_ppo.scenarios: error: {exc}\n")


# ---------------------------------------------------------------- the planner speed benchmark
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


def add_bench_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--map", default=str(Path(__file__).resolve().parent.parent / "tests/data/Simple.3dmap"),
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
    parser.add_argument("--path-cost", choices=PATH_COSTS, default="octile")
    parser.add_argument("--corner-cutting", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--load-check", action="store_true",
                        help="also write the map as a .3dmap file and time reading it: ours vs np.loadtxt")


def _time_ours(planner: VoxelPlanner, pairs: np.ndarray, algorithm: str, desc: str):
    seconds, costs, expanded = [], [], []
    for row in tqdm(pairs, desc=desc, unit="scen", file=sys.stderr):
        start, goal = tuple(int(c) for c in row[:3]), tuple(int(c) for c in row[3:])
        t = time.perf_counter()
        result = planner.search(start, goal, algorithm)
        seconds.append(time.perf_counter() - t)
        costs.append(math.inf if result is None else result.cost)
        expanded.append(0 if result is None else result.expanded)
    return np.array(seconds), np.array(costs), np.array(expanded)


def _summary(seconds: np.ndarray) -> dict:
    return {"median_ms": percentile_ms(seconds, 50), "p95_ms": percentile_ms(seconds, 95),
            "max_ms": percentile_ms(seconds, 100)}


def _time_loading(volume: np.ndarray, repeats: int = 3) -> dict:
    """Median seconds to read `volume` back from a .3dmap file: `load_volume` vs np.loadtxt plus indexing."""
    import tempfile

    from swarm_ppo.realmaps import save_3dmap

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


def bench_planner(args) -> dict:
    """Per-scenario search times on the whole (tiled, boxed) map, then ours beside scipy on a cube of it."""
    from scipy.sparse.csgraph import dijkstra

    from swarm_ppo.bench import machine

    if min(args.tile) < 1 or not 0 <= args.boxes < 1 or args.box_side < 1 or args.scipy_side < 2:
        raise ValueError("--tile must be >= 1, --boxes in [0, 1), --box-side >= 1 and --scipy-side >= 2")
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
    planner.search(tuple(pairs[0, :3]), tuple(pairs[0, :3]), args.planner)  # load the compiled search
    seconds, costs, expanded = _time_ours(planner, pairs, args.planner, "whole map")
    out["whole_map"] = {"scenarios": len(pairs), **_summary(seconds),
                        "path_cost_median": round(float(np.median(costs)), 3),
                        "path_cost_max": round(float(costs.max()), 3),
                        "expanded_median": int(np.median(expanded)), "expanded_max": int(expanded.max()),
                        "unsolved": int(np.isinf(costs).sum())}
    del planner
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
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
