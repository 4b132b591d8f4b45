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
matched when |ours - published| <= 1e-3 * published. `--landmarks K` plans with A* and K landmark lower
bounds (ALT, `pathfinding.VoxelPlanner`), computed once when the map is loaded; `--planner jps` with
jump-point search, whose tables are built when the map is loaded (both count in the summary's `setup_s`).

`python -m swarm_ppo.bench planner` (swarm_ppo/bench/planner.py) times the planner on a large map, beside
scipy's `csgraph.dijkstra` on the same graph where scipy's graph fits in memory.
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

from swarm_ppo.core.atomic import strict_json
from swarm_ppo.core.config import ConfigError
from swarm_ppo.core.moves import MOVES, move_set
from swarm_ppo.maps.dataset import DatasetError
from swarm_ppo.maps.volumes import MapFileError, load_volume
from swarm_ppo.planning.pathfinding import PATH_COSTS, PLANNERS, VoxelPlanner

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
        progress: bool = True, landmarks: int = 0) -> dict:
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
    voxel_planner = VoxelPlanner(walkable, move_set(moves), path_cost, corner_cutting, landmarks)
    if planner == "jps":
        voxel_planner.prepare_jps()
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
               "corner_cutting": corner_cutting, "moves": moves, "landmarks": landmarks, "setup_s": round(setup, 4)}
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
    parser.add_argument("--landmarks", type=int, default=0, metavar="K",
                        help="A* with K landmark lower bounds (ALT), computed when the map is loaded (default: 0)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    args = parser.parse_args(argv)
    if args.scenarios is not None and args.scenarios < 1:
        parser.error(f"--scenarios={args.scenarios} must be >= 1")
    if args.landmarks < 0:
        parser.error(f"--landmarks={args.landmarks} must be >= 0")
    if args.landmarks and args.planner != "astar":
        parser.error(f"--landmarks applies to --planner astar only, not {args.planner}")
    try:
        return run(args.map, args.scen, args.scenarios, args.planner, args.path_cost, args.corner_cutting, args.moves,
                   progress=not args.no_progress, landmarks=args.landmarks)
    except (ConfigError, DatasetError, OSError) as exc:  # MapFileError and PlannerError among them
        parser.exit(2, f"python -m swarm_ppo.scenarios: error: {exc}\n")


if __name__ == "__main__":
    main(sys.argv[1:])
