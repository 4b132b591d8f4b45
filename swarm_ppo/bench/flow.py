"""`python -m swarm_ppo.bench flow`: the flow field's cost per map (planning/flow.py) as the map grows. Per
generator and cube side, one map per call: the Darcy solve (`flow_ends` + `darcy_pressure`), the drift tables
(`velocity` + `carry_tables`), the largest |divergence| left at a free voxel that is neither inlet nor outlet,
and, at the --scipy-sizes (one call per map: they are slow), the two alternatives beside it: scipy's sparse
direct solve `spsolve` on the same linear system, assembled independently (assembly not timed; with the largest
pressure difference to ours), and the same conjugate gradients preconditioned by Jacobi instead of multigrid
(same system, same stopping test). What the field looks like: the share of free voxels that move, and of those
the share whose carry offset points toward t (a positive sum of its components). With --drift-cost, what
`drift_track` computes before an episode's first decision: the drift-aware cost-to-go of one random free target
(`planning/drift_cost.py`, at --strength, --brownian and --actuation-error) beside the deterministic field
(`distances`) that the ego views and `static_shortest_path` read, on the same map and target (issue 44's
per-decision budget).
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import torch

from swarm_ppo.core.moves import move_set
from swarm_ppo.evaluation.timing import machine, median_rate
from swarm_ppo.maps.blobs import random_obstacles
from swarm_ppo.maps.structured import structured_obstacles
from swarm_ppo.planning import flow
from swarm_ppo.planning.cost_to_go import distances
from swarm_ppo.planning.drift_cost import drift_cost_to_go

BLOB_DENSITY = (15, 1, 4, 20)  # exp2's maps (conf/data/room20.yaml): up to 15 blobs of 1-4 voxels per 20^3


def add_arguments(parser) -> None:
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 40, 64], help="cube sides")
    parser.add_argument("--generators", nargs="+", default=["blobs", "rooms", "tunnels"],
                        choices=["blobs", "rooms", "tunnels"])
    parser.add_argument("--maps", type=int, default=3, help="maps per generator and size")
    parser.add_argument("--repeats", type=int, default=3, help="timed calls per map, after a warm-up (median)")
    parser.add_argument("--inlet", choices=flow.INLETS, default="start")
    parser.add_argument("--strength", type=float, default=0.5, help="env.flow_strength of the carry tables")
    parser.add_argument("--scipy-sizes", type=int, nargs="*", default=[20],
                        help="sides where spsolve and Jacobi-preconditioned CG run beside ours (spsolve took 17 s on a "
                             "40^3 blob map, Jacobi CG 2.8 s on a 64^3 rooms map)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads(),
                        help="torch threads (the velocity and the tables; the solve runs in scipy, on one core)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--drift-cost", action="store_true",
                        help="also time the drift-aware cost-to-go of a random target beside the deterministic one")
    parser.add_argument("--brownian", type=float, default=0.1, help="env.brownian of the drift-aware cost-to-go")
    parser.add_argument("--actuation-error", type=float, default=0.0, help="its env.actuation_error")
    parser.add_argument("--moves", default="paper12", help="its env.moves (flow_vessels': paper12)")
    parser.add_argument("--collision-cost", type=float, default=100.0,
                        help="its env.potential_collision_cost (flow_vessels': 100), in pass mode")


def maps_of(generator: str, side: int, count: int, seed: int) -> np.ndarray:
    """(count, side, side, side) bool maps; blobs at exp2's density, their count scaled with the volume."""
    rng = np.random.default_rng(seed)
    if generator == "blobs":
        most, low, high, per_side = BLOB_DENSITY
        return random_obstacles(rng, count, (side,) * 3, max(1, round(most * (side / per_side) ** 3)), low, high)
    return structured_obstacles(rng, count, (side,) * 3, generator)


def bench(args) -> dict:
    if args.maps < 1 or min(args.sizes) < 2:
        raise ValueError("--maps must be >= 1 and --sizes >= 2")
    if not (0 <= args.brownian <= 1 and 0 <= args.actuation_error <= 1):
        raise ValueError("--brownian and --actuation-error are probabilities in [0, 1]")
    move_set(args.moves)  # a one-line error for a move set that does not exist
    torch.set_num_threads(args.threads)
    rows = [_row(generator, side, args) for generator in args.generators for side in args.sizes]
    drift = {"brownian": args.brownian, "actuation_error": args.actuation_error, "moves": args.moves,
             "collision_cost": args.collision_cost} if args.drift_cost else {}
    return {"benchmark": "flow", "machine": machine(), "device": args.device, "inlet": args.inlet,
            "strength": args.strength, "tol": flow.TOL, "repeats": args.repeats, **drift, "results": rows}


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _row(generator: str, side: int, args) -> dict:
    grids = torch.from_numpy(maps_of(generator, side, args.maps, args.seed)).to(args.device)
    solve_s, tables_s, divergence, moving, toward = [], [], [], [], []
    direct_s, cg_s, difference = [], [], []
    drift_s, deterministic_s = [], []
    shifts = torch.from_numpy(move_set(args.moves)).to(args.device)
    targets = np.random.default_rng(args.seed).integers(1 << 62, size=len(grids))  # one free voxel per map
    for grid, draw in zip(grids.split(1), targets, strict=True):
        last: dict = {}  # what the timed calls computed, checked after timing

        def solve(grid=grid, last=last):
            last["pressure"] = flow.darcy_pressure(grid, *flow.flow_ends(grid, args.inlet))
            _sync(args.device)

        def tables(grid=grid, last=last):
            last["tables"] = flow.carry_tables(flow.velocity(last["pressure"], grid), grid, args.strength)
            _sync(args.device)

        solve_s.append(1 / median_rate(solve, 1, args.repeats))
        tables_s.append(1 / median_rate(tables, 1, args.repeats))
        inlet, outlet = flow.flow_ends(grid, args.inlet)
        divergence.append(_max_divergence(last["pressure"], grid, inlet, outlet))
        index, prob = last["tables"]
        moves = prob > 0
        moving.append(float(moves.sum() / (~grid).sum()))
        offsets = flow.NEIGHBOURS.to(index)[index[moves]]  # (moving voxels, 3)
        toward.append(float((offsets.sum(-1) > 0).float().mean()) if moves.any() else 0.0)
        if side in args.scipy_sizes:
            arrays = [t.cpu().numpy() for t in (grid, inlet, outlet)]
            seconds, reference = _time_spsolve(*(a[0] for a in arrays))
            direct_s.append(seconds)
            difference.append(float((last["pressure"][0].cpu() - reference).abs().max()))
            cg_s.append(_time_jacobi_cg(*arrays))
        if args.drift_cost:
            free = torch.nonzero(~grid[0].flatten()).squeeze(1)
            target = free[int(draw) % len(free)][None]
            drift_s.append(1 / median_rate(lambda grid=grid, target=target, shifts=shifts, tables=last["tables"]:
                drift_cost_to_go(grid, shifts, "pass", args.collision_cost, target, *tables, args.brownian,
                                 args.actuation_error), 1, args.repeats))
            deterministic_s.append(1 / median_rate(lambda grid=grid, target=target, shifts=shifts: distances(
                grid, shifts, "pass", args.collision_cost, target), 1, args.repeats))
    med = statistics.median
    row = {"generator": generator, "size": side, "maps": len(grids),
           "free_share": round(float((~grids).float().mean()), 3),
           "solve_s_per_map": round(med(solve_s), 4), "solve_s_max": round(max(solve_s), 4),
           "tables_s_per_map": round(med(tables_s), 4),
           "total_s_per_map": round(med(s + t for s, t in zip(solve_s, tables_s, strict=True)), 4),
           "max_divergence": max(divergence), "moving_share": round(med(moving), 3),
           "toward_t_share": round(med(toward), 3)}
    if drift_s:
        row.update(drift_cost_s_per_map=round(med(drift_s), 4), drift_cost_s_max=round(max(drift_s), 4),
                   deterministic_cost_s_per_map=round(med(deterministic_s), 5))
    if direct_s:
        row.update(spsolve_s_per_map=round(med(direct_s), 4), max_abs_pressure_difference_vs_spsolve=max(difference),
                   jacobi_cg_s_per_map=round(med(cg_s), 4))
    return row


def _max_divergence(pressure: torch.Tensor, grid: torch.Tensor, inlet: torch.Tensor, outlet: torch.Tensor) -> float:
    flux = flow.face_flux(pressure, grid)
    div = flux.sum(1)  # out through the +e faces, minus in through the -e faces
    div[:, 1:] -= flux[:, 0, :-1]
    div[:, :, 1:] -= flux[:, 1, :, :-1]
    div[:, :, :, 1:] -= flux[:, 2, :, :, :-1]
    inner = ~grid & ~inlet & ~outlet
    return float(div[inner].abs().max()) if inner.any() else 0.0


def _time_jacobi_cg(grid: np.ndarray, inlet: np.ndarray, outlet: np.ndarray) -> float:
    """Seconds of darcy_pressure's conjugate gradients on one map's system with a Jacobi preconditioner in place
    of the V-cycle (what the multigrid saves); the assembly is not timed."""
    free = ~grid
    live, _ = flow._components(free, inlet, outlet)
    unknown = (live & ~inlet & ~outlet)[0]
    if not unknown.any():
        return 0.0
    laplacian, rhs, _ = flow._system(free[0], inlet[0], unknown)
    jacobi = _Jacobi(laplacian.diagonal())
    t0 = time.perf_counter()
    flow._pcg(laplacian, rhs, [(laplacian, jacobi)], flow.TOL, max_steps=100 * len(rhs))
    return time.perf_counter() - t0


class _Jacobi:
    """The preconditioner D^-1, as the coarsest level of a one-level hierarchy."""

    def __init__(self, diagonal: np.ndarray):
        self.inverse = 1.0 / diagonal

    def solve(self, r: np.ndarray) -> np.ndarray:
        return self.inverse * r


def _time_spsolve(grid: np.ndarray, inlet: np.ndarray, outlet: np.ndarray) -> tuple[float, torch.Tensor]:
    """Seconds of scipy's spsolve on one map's live unknown voxels, and its pressure. The system is assembled
    independently of planning/flow.py, with scipy's graph tools."""
    from scipy.sparse import coo_matrix, csgraph
    from scipy.sparse.linalg import spsolve

    free = ~grid
    ids = np.arange(grid.size).reshape(grid.shape)
    rows, cols = [], []
    for axis in range(3):
        lo = tuple(slice(None, -1) if a == axis else slice(None) for a in range(3))
        hi = tuple(slice(1, None) if a == axis else slice(None) for a in range(3))
        both = free[lo] & free[hi]
        rows.append(ids[lo][both])
        cols.append(ids[hi][both])
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    adjacency = coo_matrix((np.ones(2 * len(rows)), (np.r_[rows, cols], np.r_[cols, rows])),
                           shape=(grid.size, grid.size)).tocsr()
    _, labels = csgraph.connected_components(adjacency, directed=False)
    flat_in, flat_out, flat_free = inlet.ravel(), outlet.ravel(), free.ravel()
    live = np.intersect1d(labels[flat_in], labels[flat_out])
    unknown = np.flatnonzero(flat_free & ~flat_in & ~flat_out & np.isin(labels, live))
    laplacian = csgraph.laplacian(adjacency).tocsr()
    rhs = -(laplacian[unknown][:, np.flatnonzero(flat_in)] @ np.ones(int(flat_in.sum())))
    pressure = np.where(flat_in, 1.0, 0.0)
    pressure[flat_free & np.isin(labels, np.setdiff1d(labels[flat_in], live))] = 1.0  # inlet-only components
    seconds = 0.0
    if len(unknown):
        system = laplacian[unknown][:, unknown].tocsc()
        t0 = time.perf_counter()
        pressure[unknown] = spsolve(system, rhs)
        seconds = time.perf_counter() - t0
    return seconds, torch.from_numpy(pressure.reshape(grid.shape))
