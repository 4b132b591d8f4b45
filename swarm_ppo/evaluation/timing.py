"""Timing helpers shared by the benchmarks (`python -m swarm_ppo.bench`) and evaluation (exp4, Table 1).

A low module: it imports only the path-finding code it times and the scipy graph it times it against, so
that `bench`, `evaluate` and the SB3 comparison can all use it without importing each other.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from swarm_ppo.env.reference import grid_graph
from swarm_ppo.planning.pathfinding import shortest_path, walkable_mask

if TYPE_CHECKING:  # for the annotation only: the data module sits above this one
    from swarm_ppo.maps.dataset import MapSet


def machine() -> dict:
    """What a figure was measured on, stored beside it. The CPU model matters even for learned results: the same seed
    trains another network on another CPU's float rounding (docs/reliability.md)."""
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu_model": cpu_model(), "cpus": os.cpu_count(), "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(), "date": time.strftime("%Y-%m-%d")}


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (Linux), else what `platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def median_rate(fn, work: float, repeats: int) -> float:
    """Median over `repeats` of work / seconds of one call of `fn` (after one warm-up call)."""
    fn()
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        rates.append(work / (time.perf_counter() - t0))
    return statistics.median(rates)


def time_pathfinding(maps: MapSet, moves: np.ndarray, repeats: int) -> dict:
    """Milliseconds per map, (0,0,0) -> t for one particle: our A* and Dijkstra, scipy's Dijkstra."""
    from scipy.sparse.csgraph import dijkstra

    walk = walkable_mask(maps.obstacles, (1, 1, 1))
    goal = tuple(s - 1 for s in maps.size)
    result = {}
    for algo in ("astar", "dijkstra"):
        def run(algo=algo):
            for w in walk:
                shortest_path(w, moves, (0, 0, 0), goal, algo)
        result[f"{algo}_ms_per_map"] = round(1e3 / median_rate(run, len(walk), repeats), 4)
    # scipy needs a sparse graph: building it is timed separately from its Dijkstra.
    graphs = [grid_graph(w, moves) for w in walk]
    goal_id = int(np.ravel_multi_index(goal, maps.size))

    def run_scipy():
        for g in graphs:
            dijkstra(g, indices=0, min_only=True)[goal_id]

    result["scipy_dijkstra_ms_per_map"] = round(1e3 / median_rate(run_scipy, len(graphs), repeats), 4)
    result["scipy_graph_build_ms_per_map"] = round(
        1e3 / median_rate(lambda: [grid_graph(w, moves) for w in walk[:10]], 10, 1), 4)
    return result
