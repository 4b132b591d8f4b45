"""A steady "blood flow" field per map (issue: flow): Darcy (potential) flow through the free voxels, and the
tables the env's drift step reads.

Graph. The free voxels, 6-connected: conductance 1 across every face between two free voxels; walls and the map
border are impermeable (no flux). Units: the inlet-outlet pressure drop is 1, so a flux is a pressure difference
and every speed lies in [0, 1].

Ends (`flow_ends`). `inlet="start"`: the inlet is the free voxels on the three map faces through the start
corner (x = 0, y = 0 or z = 0), the outlet those on the three faces through the far corner t = (X-1, Y-1, Z-1),
so the flow runs with the paper's delivery direction; `inlet="target"` swaps the two (flow against it). The
faces of the two sets meet along six of the cube's twelve edges (x = 0 and y = Y-1, ...): a free voxel there is
on both, and is neither inlet nor outlet (an ordinary free voxel), so that "target" is exactly the swap of
"start" and its velocity exactly the negative. Every generator has free voxels on both sets: blobs and rooms
keep most of every face free, and the vessel generator's chambers at (0,0,0) and t lie on them (its tube and
branches may touch more faces, each contact then an inlet or an outlet).

Pressure (`darcy_pressure`). p = 1 on inlet voxels, p = 0 on outlet voxels, and at every other free voxel v the
discrete Laplace equation sum over free face neighbours u of (p_u - p_v) = 0: the net flux out of v, its
divergence, is 0. A free component (face-connected, `scipy.ndimage.label`) that touches no inlet or no outlet
carries no flow and gets a constant pressure exactly: 1 if it touches an inlet, else 0. Obstacle voxels: 0.
The solver, per map on the host (scipy; a field is built once per map set, and the result goes to the input's
device): conjugate gradients on the graph Laplacian of the unknown voxels, preconditioned by one V-cycle of
smoothed-aggregation multigrid (aggregates: the connected parts of 2x2x2 blocks, so none reaches across a wall;
one damped Jacobi sweep before and after; the coarsest level by sparse LU), until the largest |divergence| of
the true residual is at most `tol` (1e-12, flux units). It takes 20-60 steps on the generators' maps up to
64^3 (0.3-0.5 s there), where Jacobi-preconditioned CG took 1,770-2,080 steps on rooms maps (2.6 s), and a
sparse direct solve took 17 s on a 40^3 blob map (docs/performance.md, "Flow field solve").

Velocity (`face_flux`, `velocity`). The flux across the +x, +y, +z face of each voxel is p_v - p_{v+e} where
both voxels are free, else 0; the velocity -grad p at a free voxel is, per axis, the mean of the flux across its
two faces on that axis (a wall or border face counts 0).

Drift (`carry_tables`). Per voxel, the index into `NEIGHBOURS` (the 26 unit offsets {-1,0,1}^3 without the
centre, in `itertools.product` order) of the offset closest in direction to the velocity (largest cosine; ties:
the lowest index), and the probability that an undelivered particle there is carried one voxel that way in a
step: min(1, strength * |v| / mean |v|), the mean over the map's free voxels with nonzero speed, so strength
means the same on every map size (0.5 carries a voxel of average speed with probability 0.5, a channel twice as
fast with 1.0). Narrow channels carry faster: the same flux through fewer faces. Speeds below `SPEED_FLOOR`
count as 0 (probability 0, index 0): where the exact flow is 0 (dead-end branches, sealed rooms' doorsteps) the
solver leaves flux noise (a few 1e-12 at `tol`, measured on 64^3 maps), which must not enter the mean.

Everything is deterministic (no randomness here); every function returns on the device of its input (the
tables are computed there, the pressure on the host).
"""

from __future__ import annotations

import itertools

import numpy as np
import torch
from scipy import ndimage, sparse
from scipy.sparse import csgraph
from scipy.sparse.linalg import splu

NEIGHBOURS = torch.tensor([o for o in itertools.product((-1, 0, 1), repeat=3) if o != (0, 0, 0)])  # (26, 3)
INLETS = ("start", "target")
TOL = 1e-12  # largest |divergence| a solved map keeps, flux units
SPEED_FLOOR = 1e-9  # |v| at or below this counts as 0: far above the solver's noise, far below any real flow
COARSEST = 500  # unknowns of the coarsest multigrid level, solved directly
MAX_LEVELS = 25
MAX_STEPS = 500  # conjugate-gradient steps before a map is declared unsolved (it takes 20-60)


def flow_ends(obstacles: torch.Tensor, inlet: str) -> tuple[torch.Tensor, torch.Tensor]:
    """The inlet and outlet masks (N, X, Y, Z) bool of each map: the free voxels on the three faces through the
    start corner and on the three through t (inlet="start"), or the two swapped (inlet="target"). A voxel on
    both (the six edges where such faces meet) is in neither."""
    if inlet not in INLETS:
        raise ValueError(f"inlet must be one of {INLETS}, got {inlet!r}")
    near = torch.zeros(obstacles.shape[1:], dtype=torch.bool, device=obstacles.device)
    far = torch.zeros_like(near)
    near[0], near[:, 0], near[:, :, 0] = True, True, True
    far[-1], far[:, -1], far[:, :, -1] = True, True, True
    near, far = near & ~far, far & ~near
    free = ~obstacles
    start, target = free & near, free & far
    return (start, target) if inlet == "start" else (target, start)


def darcy_pressure(obstacles: torch.Tensor, inlet_mask: torch.Tensor, outlet_mask: torch.Tensor,
                   tol: float = TOL) -> torch.Tensor:
    """(N, X, Y, Z) float64 pressure: 1 on the inlet, 0 on the outlet, harmonic on every other free voxel of a
    component that touches both (its |divergence| at most `tol`), constant on every other component, 0 on
    obstacles. The masks count on free voxels only; a voxel in both is refused. Solved on the host, map by map
    (a flow field is built once per map set); the result is on the input's device."""
    free = (~obstacles).cpu().numpy()
    inlet, outlet = inlet_mask.cpu().numpy() & free, outlet_mask.cpu().numpy() & free
    if (inlet & outlet).any():
        raise ValueError("a voxel is both inlet and outlet")
    live, inlet_only = _components(free, inlet, outlet)
    pressure = (inlet | inlet_only).astype(np.float64)  # the Dirichlet values and the inlet-only components' constant
    for p, f, i, unknown in zip(pressure, free, inlet, live & ~inlet & ~outlet, strict=True):
        if unknown.any():
            laplacian, rhs, cells = _system(f, i, unknown)
            p[unknown] = _pcg(laplacian, rhs, _hierarchy(laplacian, cells), tol)
    return torch.from_numpy(pressure).to(obstacles.device)


def _components(free: np.ndarray, inlet: np.ndarray, outlet: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(live, inlet_only) (N, X, Y, Z) bool: the free voxels of the components that touch an inlet and an outlet,
    and of those that touch an inlet only. One labelling of the whole batch."""
    structure = np.zeros((3, 3, 3, 3), dtype=bool)  # face neighbours inside one map, nothing across the batch axis
    structure[1] = ndimage.generate_binary_structure(3, 1)
    labels, count = ndimage.label(free, structure)
    touches_in = np.bincount(labels[inlet], minlength=count + 1) > 0
    touches_out = np.bincount(labels[outlet], minlength=count + 1) > 0
    touches_in[0] = touches_out[0] = False  # label 0: obstacles
    return (touches_in & touches_out)[labels], (touches_in & ~touches_out)[labels]


def _system(free: np.ndarray, inlet: np.ndarray, unknown: np.ndarray) -> tuple[sparse.csr_matrix, np.ndarray,
                                                                               np.ndarray]:
    """One map's linear system over its unknown voxels (in C order): the graph Laplacian A (the free face
    neighbours on the diagonal, -1 per unknown-unknown face) and b (the inlet neighbours: their p = 1 moved to
    the right-hand side), with each unknown's (x, y, z)."""
    ids = np.full(free.shape, -1, dtype=np.int64)
    count = int(unknown.sum())
    ids[unknown] = np.arange(count)
    degree, rhs = np.zeros(free.shape), np.zeros(count)
    rows, cols = [], []
    for axis in range(3):
        lo = tuple(slice(None, -1) if a == axis else slice(None) for a in range(3))
        hi = tuple(slice(1, None) if a == axis else slice(None) for a in range(3))
        degree[lo] += free[lo] & free[hi]
        degree[hi] += free[lo] & free[hi]
        both = unknown[lo] & unknown[hi]
        rows.append(ids[lo][both])
        cols.append(ids[hi][both])
        for a, b in ((lo, hi), (hi, lo)):  # an unknown with an inlet neighbour across this face
            rhs += np.bincount(ids[a][unknown[a] & inlet[b]], minlength=count)
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    off = sparse.coo_matrix((-np.ones(2 * len(rows)), (np.r_[rows, cols], np.r_[cols, rows])), shape=(count, count))
    return (off + sparse.diags(degree[unknown])).tocsr(), rhs, np.argwhere(unknown)


def _hierarchy(a: sparse.csr_matrix, cells: np.ndarray) -> list:
    """Smoothed-aggregation multigrid levels of A, each (A, Jacobi weights, P, R = P^T), the last (A, its LU).

    Aggregates: the connected parts (in the level's matrix graph) of each 2x2x2 block of the level's cells, so no
    aggregate reaches across a wall; below the finest level the tentative piecewise-constant prolongator T is
    smoothed by one damped Jacobi step, P = (I - w D^-1 A) T, and the next level is the Galerkin product P^T A P."""
    levels = []
    while a.shape[0] > COARSEST and len(levels) < MAX_LEVELS:
        blocks = cells // 2
        key = np.ravel_multi_index(blocks.T, blocks.max(0) + 1)
        upper = sparse.triu(a, 1).tocoo()
        inside = key[upper.row] == key[upper.col]
        links = sparse.coo_matrix((np.ones(int(inside.sum())), (upper.row[inside], upper.col[inside])), shape=a.shape)
        count, aggregate = csgraph.connected_components(links, directed=False)
        if count > 0.9 * a.shape[0]:  # coarsening has stalled
            break
        diagonal = a.diagonal()
        weight = 4 / (3 * _spectral_radius(a, diagonal, steps=15 if levels else 0))
        prolong = sparse.csr_matrix((np.ones(a.shape[0]), (np.arange(a.shape[0]), aggregate)),
                                    shape=(a.shape[0], count))  # tentative: piecewise constant
        if levels:  # on the finest level smoothing P cost more setup time than it saved in steps (measured)
            prolong = (prolong - sparse.diags(weight / diagonal) @ (a @ prolong)).tocsr()
        restrict = prolong.T.tocsr()
        levels.append((a, weight / diagonal, prolong, restrict))
        a = (restrict @ (a @ prolong)).tocsr()
        cells = np.zeros((count, 3), dtype=np.int64)
        cells[aggregate] = blocks
    levels.append((a, splu(a.tocsc())))
    return levels


def _spectral_radius(a: sparse.csr_matrix, diagonal: np.ndarray, steps: int = 15) -> float:
    """An estimate of rho(D^-1 A) from above: power iteration from a fixed start, 5% added, capped by Gershgorin's
    bound (alone with steps=0: on the finest level it is 2, exact enough)."""
    gershgorin = float((abs(a).sum(1).A1 / diagonal).max())
    if not steps:
        return gershgorin
    x = np.cos(np.arange(a.shape[0]) * 2.0)  # fixed, deterministic, not orthogonal to the top mode in practice
    rho = 0.0
    for _ in range(steps):
        y = (a @ x) / diagonal
        norm = _dot(y, y) ** 0.5
        rho, x = norm / _dot(x, x) ** 0.5, y / norm
    return min(gershgorin, 1.05 * rho)


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """a . b in numpy's own loop: BLAS's threads, busy-waiting, can slow a dot product 50-fold on shared cores."""
    return float(np.einsum("i,i->", a, b))


def _v_cycle(levels: list, r: np.ndarray, k: int = 0) -> np.ndarray:
    """One V-cycle from x = 0: a Jacobi sweep, the coarse correction, a Jacobi sweep (symmetric: a valid CG
    preconditioner)."""
    if k == len(levels) - 1:
        return levels[k][1].solve(r)
    a, jacobi, prolong, restrict = levels[k]
    x = jacobi * r
    x += prolong @ _v_cycle(levels, restrict @ (r - a @ x), k + 1)
    x += jacobi * (r - a @ x)
    return x


def _pcg(a: sparse.csr_matrix, b: np.ndarray, levels: list, tol: float, max_steps: int = MAX_STEPS) -> np.ndarray:
    """x with max |b - A x| <= tol, by conjugate gradients preconditioned with one V-cycle per step. The stopping
    test reads the true residual, not the recurrence's."""
    x, r = np.zeros_like(b), b.copy()
    z = _v_cycle(levels, r)
    d, rz = z.copy(), _dot(r, z)
    for _ in range(max_steps):
        q = a @ d
        alpha = rz / _dot(d, q)
        x += alpha * d
        r -= alpha * q
        if np.abs(r).max() <= tol:
            r = b - a @ x
            if np.abs(r).max() <= tol:
                return x
        z = _v_cycle(levels, r)
        rz, rz_old = _dot(r, z), rz
        d = z + (rz / rz_old) * d
    raise RuntimeError(f"darcy_pressure: not converged to {tol} in {max_steps} steps")


def face_flux(pressure: torch.Tensor, obstacles: torch.Tensor) -> torch.Tensor:
    """(N, 3, X, Y, Z): the flux p_v - p_{v+e} across the +x, +y, +z face of each voxel where both voxels are
    free, else 0 (walls, and the last layer along each axis: the border)."""
    free = ~obstacles
    flux = torch.zeros((pressure.shape[0], 3, *pressure.shape[1:]), dtype=pressure.dtype, device=pressure.device)
    for axis in range(3):
        lo = (slice(None),) * (axis + 1) + (slice(None, -1),)
        hi = (slice(None),) * (axis + 1) + (slice(1, None),)
        flux[:, axis][lo] = torch.where(free[lo] & free[hi], pressure[lo] - pressure[hi], 0.0)
    return flux


def velocity(pressure: torch.Tensor, obstacles: torch.Tensor) -> torch.Tensor:
    """(N, X, Y, Z, 3) float32 -grad p: per axis the mean of the flux across a voxel's two faces (0 on
    obstacles, whose faces carry none)."""
    flux = face_flux(pressure, obstacles)
    v = flux.clone()
    v[:, 0, 1:] += flux[:, 0, :-1]  # the -x face of v is the +x face of v - e_x
    v[:, 1, :, 1:] += flux[:, 1, :, :-1]
    v[:, 2, :, :, 1:] += flux[:, 2, :, :, :-1]
    return (0.5 * v).permute(0, 2, 3, 4, 1).float().contiguous()


def carry_tables(velocity: torch.Tensor, obstacles: torch.Tensor, strength: float,
                 rows_per_chunk: int = 1 << 16) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, X*Y*Z) int64 index into NEIGHBOURS of the offset closest in direction to the velocity, and (N, X*Y*Z)
    float32 probability min(1, strength * |v| / mean |v|) of being carried one voxel along it per step (flat voxel
    x*Y*Z + y*Z + z). Where |v| <= SPEED_FLOOR, or on obstacles: index 0, probability 0."""
    if strength < 0:
        raise ValueError(f"strength must be >= 0, got {strength}")
    n = velocity.shape[0]
    v = velocity.reshape(n, -1, 3).double()
    speed = v.norm(dim=-1)  # (N, V)
    moving = (speed > SPEED_FLOOR) & ~obstacles.reshape(n, -1)
    units = NEIGHBOURS.to(v) / NEIGHBOURS.to(v).norm(dim=1, keepdim=True)  # (26, 3)
    flat = v.reshape(-1, 3)
    # cosine up to the factor 1/|v|, which one voxel's 26 candidates share; argmax keeps the first maximum
    index = torch.cat([(rows @ units.T).argmax(1) for rows in flat.split(rows_per_chunk)]).view(n, -1)
    mean = (speed * moving).sum(1) / moving.sum(1).clamp(min=1)
    prob = (strength * speed / mean.clamp(min=SPEED_FLOOR)[:, None]).clamp(max=1.0)
    return torch.where(moving, index, 0), torch.where(moving, prob, 0.0).float()
