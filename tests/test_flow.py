"""The flow field (swarm_ppo/planning/flow.py) against independent references: mass conservation on every
generator's maps, channels solved by hand, scipy's sparse direct solve of the assembled graph Laplacian, narrow
channels carrying faster, the reversed flow, and the carry tables against a brute-force cosine."""

import json

import numpy as np
import pytest
import torch
from scipy.sparse import coo_matrix, csgraph
from scipy.sparse.linalg import spsolve

from swarm_ppo.bench.__main__ import main as bench_main
from swarm_ppo.maps.blobs import random_obstacles
from swarm_ppo.maps.structured import structured_obstacles
from swarm_ppo.planning.flow import NEIGHBOURS, carry_tables, darcy_pressure, face_flux, flow_ends, velocity


def blob_maps(count=3, side=12, seed=0):
    return torch.from_numpy(random_obstacles(np.random.default_rng(seed), count, (side,) * 3, 60, 1, 8))


def structured(generator, count=1, side=16, seed=0):
    return torch.from_numpy(structured_obstacles(np.random.default_rng(seed), count, (side,) * 3, generator))


MAPS = {"blobs": lambda: blob_maps(), "rooms": lambda: structured("rooms", 2),
        "vessels": lambda: structured("tunnels", 2)}


def divergence(flux: torch.Tensor) -> torch.Tensor:
    """(N, X, Y, Z) net flux out of each voxel: out through its +e faces minus in through its -e faces."""
    out = flux.sum(1)
    out[:, 1:] -= flux[:, 0, :-1]
    out[:, :, 1:] -= flux[:, 1, :, :-1]
    out[:, :, :, 1:] -= flux[:, 2, :, :, :-1]
    return out


def solve(grids, inlet="start"):
    ends = flow_ends(grids, inlet)
    return darcy_pressure(grids, *ends), ends


# --- the ends ------------------------------------------------------------------------------------------------------


def test_ends_of_an_empty_cube_by_hand():
    inlet, outlet = flow_ends(torch.zeros(1, 4, 4, 4, dtype=torch.bool), "start")
    # 37 voxels on the three faces through (0,0,0), 37 on those through t, 18 on both (some coordinate 0 and some 3)
    assert inlet.sum() == outlet.sum() == 37 - 18 and not (inlet & outlet).any()
    assert inlet[0, 0, 0, 0] and outlet[0, 3, 3, 3] and not inlet[0, 0, 3, 1] and not outlet[0, 0, 3, 1]
    assert not inlet[0, 1:3, 1:3, 1:3].any() and not outlet[0, 1:3, 1:3, 1:3].any()
    swapped = flow_ends(torch.zeros(1, 4, 4, 4, dtype=torch.bool), "target")
    assert torch.equal(swapped[0], outlet) and torch.equal(swapped[1], inlet)
    grid = torch.zeros(1, 4, 4, 4, dtype=torch.bool)
    grid[0, 0] = True  # obstacles are never an end
    assert not flow_ends(grid, "start")[0][0, 0].any()
    with pytest.raises(ValueError, match="inlet must be one of"):
        flow_ends(grid, "middle")


@pytest.mark.parametrize("inlet", ["start", "target"])
@pytest.mark.parametrize("generator", ["blobs", "rooms", "tunnels"])
def test_every_generator_gets_a_flow(generator, inlet):
    grids = blob_maps(8, 16, 3) if generator == "blobs" else structured(generator, 8, 16, 3)
    pressure, (ins, outs) = solve(grids, inlet)
    div = divergence(face_flux(pressure, grids))
    assert (ins.flatten(1).sum(1) > 0).all() and (outs.flatten(1).sum(1) > 0).all()
    assert ((div * ins).flatten(1).sum(1) > 1e-3).all()  # a real flow on every map


# --- 1. mass conservation --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("inlet", ["start", "target"])
@pytest.mark.parametrize("kind", sorted(MAPS))
def test_mass_is_conserved(kind, inlet):
    grids = MAPS[kind]()
    pressure, (ins, outs) = solve(grids, inlet)
    assert pressure.dtype == torch.float64 and pressure.shape == grids.shape
    free = ~grids
    assert (pressure[grids] == 0).all() and (pressure[ins] == 1).all() and (pressure[outs] == 0).all()
    assert pressure.min() >= -1e-9 and pressure.max() <= 1 + 1e-9  # the maximum principle, to the solver's tolerance
    div = divergence(face_flux(pressure, grids))
    inner = free & ~ins & ~outs
    assert inner.sum() > 100 and div[inner].abs().max() <= 1e-6
    assert div[grids].abs().max() == 0
    from_inlet, into_outlet = (div * ins).flatten(1).sum(1), -(div * outs).flatten(1).sum(1)
    assert (from_inlet > 1e-3).all()
    torch.testing.assert_close(from_inlet, into_outlet, rtol=0, atol=1e-6 * inner.flatten(1).sum(1).max().item())


# --- 2. by hand -----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("length", [2, 3, 7, 20])
def test_a_straight_channel_by_hand(length):
    grid = torch.ones(1, length, 3, 3, dtype=torch.bool)
    grid[0, :, 1, 1] = False  # a 1-voxel tube along x: only its ends lie on a map face
    pressure, (ins, outs) = solve(grid)
    assert ins.sum() == outs.sum() == 1 and ins[0, 0, 1, 1] and outs[0, -1, 1, 1]
    x = torch.arange(length, dtype=torch.float64)
    torch.testing.assert_close(pressure[0, :, 1, 1], 1 - x / (length - 1), rtol=0, atol=1e-12)
    flux = face_flux(pressure, grid)
    torch.testing.assert_close(flux[0, 0, :-1, 1, 1], torch.full((length - 1,), 1 / (length - 1), dtype=torch.float64),
                               rtol=0, atol=1e-12)
    assert flux[0, :, -1].abs().max() == 0 and flux[0, 1:].abs().max() == 0  # the border and the walls carry none
    v = velocity(pressure, grid)[0, :, 1, 1]  # the mean of the two x faces: half at the two ends
    speed = torch.full((length,), 1 / (length - 1))
    speed[[0, -1]] /= 2
    torch.testing.assert_close(v[:, 0], speed)
    assert v[:, 1:].abs().max() == 0


def test_two_parallel_tubes_by_hand():
    grid = torch.ones(1, 8, 5, 6, dtype=torch.bool)
    grid[0, :, 1, 1] = False  # tube A: straight along x, 7 faces
    path_b = ([(x, 3, 1) for x in range(3)] + [(2, 3, z) for z in (2, 3, 4)] + [(x, 3, 4) for x in (3, 4, 5)]
              + [(5, 3, z) for z in (3, 2, 1)] + [(x, 3, 1) for x in (6, 7)])  # tube B: up, across, down: 13 faces
    for v in path_b:
        grid[(0, *v)] = False
    pressure, (ins, outs) = solve(grid)
    assert ins.sum() == outs.sum() == 2
    flux = face_flux(pressure, grid)
    torch.testing.assert_close(flux[0, 0, :-1, 1, 1], torch.full((7,), 1 / 7, dtype=torch.float64), rtol=0, atol=1e-12)
    b = torch.tensor([pressure[(0, *v)] for v in path_b], dtype=torch.float64)
    torch.testing.assert_close(b, 1 - torch.arange(14, dtype=torch.float64) / 13, rtol=0, atol=1e-12)
    # the flux ratio of two resistors in parallel: their lengths inverted
    assert abs(flux[0, 0, 0, 1, 1] / flux[0, 0, 0, 3, 1] - 13 / 7) < 1e-10


def test_components_without_both_ends_carry_nothing():
    grid = torch.zeros(1, 8, 8, 8, dtype=torch.bool)
    grid[0, 2, :3, :3] = grid[0, :3, 2, :3] = grid[0, :3, :3, 2] = True  # a sealed box (0..1)^3 on the inlet faces
    grid[0, 3:6, 3:6, 3:6] = True
    grid[0, 4, 4, 4] = False  # a sealed pocket inside a block
    pressure, (ins, outs) = solve(grid)
    assert (pressure[0, :2, :2, :2] == 1).all()  # touches the inlet only: the inlet's pressure, exactly
    assert pressure[0, 4, 4, 4] == 0
    flux = face_flux(pressure, grid)
    assert flux[0, :, :2, :2, :2].abs().max() == 0
    v = velocity(pressure, grid)
    assert v[0, :2, :2, :2].abs().max() == 0 and v[0, 4, 4, 4].abs().max() == 0
    assert divergence(flux)[~grid & ~ins & ~outs].abs().max() <= 1e-6  # and the rest still flows
    solid = torch.ones(1, 4, 4, 4, dtype=torch.bool)
    solid[0, 0, 0, 0] = False  # no outlet at all: no flow, no NaN
    index, prob = carry_tables(velocity(solve(solid)[0], solid), solid, 0.5)
    assert (prob == 0).all() and (index == 0).all()
    with pytest.raises(ValueError, match="both inlet and outlet"):
        darcy_pressure(grid, ins, ins)


# --- 3. a second implementation ------------------------------------------------------------------------------------


def spsolve_pressure(grid: np.ndarray, inlet: np.ndarray, outlet: np.ndarray) -> np.ndarray:
    """The pressure by scipy: the graph Laplacian of the free voxels' face graph, the Dirichlet rows moved to the
    right-hand side, spsolve on the unknowns of the components that touch an inlet and an outlet; every other
    component at the inlet's pressure if it touches an inlet, else 0."""
    free = ~grid
    ids = np.arange(grid.size).reshape(grid.shape)
    edges = []
    for axis in range(3):
        a, b = np.moveaxis(ids, axis, 0)[:-1], np.moveaxis(ids, axis, 0)[1:]
        both = np.moveaxis(free, axis, 0)[:-1] & np.moveaxis(free, axis, 0)[1:]
        edges.append(np.stack([a[both], b[both]], 1))
    edges = np.concatenate(edges)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(grid.size,) * 2)
    graph = (graph + graph.T).tocsr()
    _, label = csgraph.connected_components(graph, directed=False)
    fin, fout, ffree = inlet.ravel(), outlet.ravel(), free.ravel()
    touch_in, touch_out = set(label[fin & ffree]), set(label[fout & ffree])
    p = np.zeros(grid.size)
    for c in set(label[ffree]):
        members = (label == c) & ffree
        if c not in touch_in or c not in touch_out:
            p[members] = 1.0 if c in touch_in else 0.0
            continue
        p[members & fin] = 1.0
        unknown = np.flatnonzero(members & ~fin & ~fout)
        if len(unknown):
            lap = csgraph.laplacian(graph).tocsr()
            fixed = np.flatnonzero(members & (fin | fout))
            rhs = -lap[unknown][:, fixed] @ p[fixed]
            p[unknown] = spsolve(lap[unknown][:, unknown].tocsc(), rhs)
    return p.reshape(grid.shape)


@pytest.mark.parametrize("inlet", ["start", "target"])
@pytest.mark.parametrize("kind", ["blobs", "rooms", "vessels", "split", "larger"])
def test_pressure_equals_scipy_spsolve(kind, inlet):
    if kind == "larger":  # three or four multigrid levels, where the small maps above get one or two
        grids = [blob_maps(1, 20, 6), structured("rooms", 1, 32, 6), structured("tunnels", 1, 64, 0)]
        for grid in grids:
            pressure, (ins, outs) = solve(grid, inlet)
            assert np.abs(pressure[0].numpy() - spsolve_pressure(grid[0].numpy(), ins[0].numpy(),
                                                                 outs[0].numpy())).max() <= 1e-9
        return
    if kind == "split":  # a wall across the map: two live components, a sealed box and pockets
        grids = blob_maps(2, 10, 5)
        grids[:, 5] = True
        grids[:, :3, :3, 2] = grids[:, 2, :3, :3] = grids[:, :3, 2, :3] = True
    elif kind == "blobs":
        grids = blob_maps(3, 12, 1)
    else:
        grids = structured("rooms" if kind == "rooms" else "tunnels", 2, 12, 2)
    pressure, (ins, outs) = solve(grids, inlet)
    for grid, p, i, o in zip(grids.numpy(), pressure.numpy(), ins.numpy(), outs.numpy(), strict=True):
        assert np.abs(p - spsolve_pressure(grid, i, o)).max() <= 1e-9


def test_same_input_same_output():
    grids = structured("rooms", 2, 14, 4)
    first, second = solve(grids)[0], solve(grids)[0]
    assert torch.equal(first, second)
    alone = solve(grids[1:])[0]  # one map alone or in a batch: the same field
    torch.testing.assert_close(alone[0], first[1], rtol=0, atol=1e-10)
    v = velocity(first, grids)
    a, b = carry_tables(v, grids, 0.5), carry_tables(v, grids, 0.5)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])


# --- 4. narrow channels carry faster ----------------------------------------------------------------------------------


def test_narrow_channels_carry_faster():
    grid = torch.ones(1, 14, 5, 5, dtype=torch.bool)
    grid[0, :7, 1:4, 1:4] = False  # a wide 3x3 section, x = 0..6, touching the x = 0 face only
    grid[0, 7:, 2, 2] = False  # then a 1-voxel tube, x = 7..13, ending on the x = 13 face
    pressure, (ins, outs) = solve(grid)
    assert ins.sum() == 9 and outs.sum() == 1
    flux = face_flux(pressure, grid)
    total = divergence(flux)[ins].sum()
    # every face of the tube carries the whole flux: mass conservation along a path
    torch.testing.assert_close(flux[0, 0, 6:13, 2, 2], total.expand(7), rtol=0, atol=1e-9)
    speed = velocity(pressure, grid).norm(dim=-1)[0]
    wide, narrow = speed[1:6, 1:4, 1:4], speed[8:13, 2, 2]
    torch.testing.assert_close(flux[0, 0, 2, 1:4, 1:4].sum(), total, rtol=0, atol=1e-9)  # 9 faces share it
    assert narrow.min() > 2 * wide.max()  # the same flux through 9 faces or through 1
    index, prob = carry_tables(velocity(pressure, grid), grid, 0.1)
    prob = prob.view(14, 5, 5)
    assert prob[8:13, 2, 2].min() > prob[1:6, 1:4, 1:4].max() > 0
    assert (NEIGHBOURS[index.view(14, 5, 5)[8:13, 2, 2]] == torch.tensor([1, 0, 0])).all()


# --- 5. the reversed flow -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", sorted(MAPS))
def test_target_inlet_reverses_the_flow(kind):
    grids = MAPS[kind]()
    forward, backward = solve(grids, "start")[0], solve(grids, "target")[0]
    free = ~grids
    torch.testing.assert_close(backward[free], 1 - forward[free], rtol=0, atol=1e-9)
    v_start, v_target = velocity(forward, grids), velocity(backward, grids)
    torch.testing.assert_close(v_target, -v_start, rtol=0, atol=1e-7)
    (i_start, p_start), (i_target, p_target) = carry_tables(v_start, grids, 0.5), carry_tables(v_target, grids, 0.5)
    torch.testing.assert_close(p_target, p_start, rtol=1e-4, atol=1e-6)
    # reversed, the reversed offset is as good as the one chosen (a near-tie may pick another of equal cosine)
    moving = p_start > 0
    flat = v_target.reshape(len(grids), -1, 3).double()[moving]
    chosen = (flat * unit(NEIGHBOURS[i_target[moving]])).sum(-1)
    reversed_ = (flat * unit(-NEIGHBOURS[i_start[moving]])).sum(-1)
    assert moving.sum() > 100 and (reversed_ >= chosen - 1e-6 * flat.norm(dim=-1)).all()


# --- 6. the carry tables ----------------------------------------------------------------------------------------------


def unit(offsets: torch.Tensor) -> torch.Tensor:
    offsets = offsets.double()
    return offsets / offsets.norm(dim=-1, keepdim=True)


def test_neighbours_are_the_product_order_without_the_centre():
    assert NEIGHBOURS.shape == (26, 3) and NEIGHBOURS.dtype == torch.int64
    assert NEIGHBOURS[0].tolist() == [-1, -1, -1] and NEIGHBOURS[12].tolist() == [0, 0, -1]
    assert NEIGHBOURS[13].tolist() == [0, 0, 1] and NEIGHBOURS[21].tolist() == [1, 0, 0]
    assert NEIGHBOURS[25].tolist() == [1, 1, 1] and len({tuple(o) for o in NEIGHBOURS.tolist()}) == 26


def test_carry_offsets_maximise_the_cosine():
    rng = np.random.default_rng(0)
    grids = torch.from_numpy(rng.random((2, 6, 7, 5)) < 0.2)
    v = torch.from_numpy(rng.normal(size=(2, 6, 7, 5, 3)).astype(np.float32))
    v[0, :2] = 0  # no flow
    v[1, 0, 0, 0] = torch.tensor([3.0, 0, 0])  # exactly along +x
    v[1, 0, 0, 1] = torch.tensor([-2.0, 2.0, 0])  # exactly along (-1, 1, 0)
    v[1, 0, 0, 2] = torch.tensor([1.0, 1.0, 1.0])  # exactly along (1, 1, 1)
    grids[1, 0, 0, :3] = False
    v[grids] = 0
    index, prob = carry_tables(v, grids, 0.5)
    assert index.shape == prob.shape == (2, 6 * 7 * 5) and index.dtype == torch.int64 and prob.dtype == torch.float32
    flat = v.reshape(2, -1, 3).double().numpy()
    offsets = NEIGHBOURS.double().numpy()
    speed = np.linalg.norm(flat, axis=-1)
    cosine = flat @ offsets.T / (np.linalg.norm(offsets, axis=1) * np.maximum(speed, 1e-300)[..., None])  # brute force
    moving = speed > 0
    chosen = np.take_along_axis(cosine, index.numpy()[..., None], -1)[..., 0]
    assert (chosen[moving] >= cosine[moving].max(-1) - 1e-12).all()
    assert (index.numpy()[~moving] == 0).all()  # no flow: the lowest index, and never carried
    assert index[1, 0] == 21 and index[1, 1].tolist() == NEIGHBOURS.tolist().index([-1, 1, 0]) and index[1, 2] == 25
    mean = np.array([speed[m][moving[m]].mean() for m in range(2)])
    expected = np.where(moving, np.minimum(1, 0.5 * speed / mean[:, None]), 0)
    np.testing.assert_allclose(prob.numpy(), expected, rtol=1e-6, atol=0)


def test_carry_probability_by_hand():
    v = torch.zeros(1, 2, 2, 2, 3)
    v[0, 0, 0, 0, 0] = 1.0  # speeds 1, 2, 3 on three voxels: mean 2
    v[0, 0, 0, 1, 1] = -2.0
    v[0, 0, 1, 0, 2] = 3.0
    grids = torch.zeros(1, 2, 2, 2, dtype=torch.bool)
    grids[0, 1, 1, 1] = True
    for strength, expected in ((0.5, [0.25, 0.5, 0.75]), (1.0, [0.5, 1.0, 1.0]), (0.0, [0, 0, 0])):
        _, prob = carry_tables(v, grids, strength)
        assert prob[0, :3].tolist() == pytest.approx(expected) and (prob[0, 3:] == 0).all()
    index, _ = carry_tables(v, grids, 0.5)
    assert [NEIGHBOURS[i].tolist() for i in index[0, :3]] == [[1, 0, 0], [0, -1, 0], [0, 0, 1]]
    with pytest.raises(ValueError, match="strength"):
        carry_tables(v, grids, -0.1)


# --- devices and the benchmark ---------------------------------------------------------------------------------------


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU (torch sees none)")
def test_cuda_field_equals_cpu_field():
    grids = torch.cat([blob_maps(2, 12), structured("rooms", 1, 12), structured("tunnels", 1, 12)])
    cpu, cuda = solve(grids)[0], solve(grids.cuda())[0]
    assert cuda.device.type == "cuda"
    torch.testing.assert_close(cuda.cpu(), cpu, rtol=0, atol=1e-10)
    v_cpu, v_cuda = velocity(cpu, grids), velocity(cuda, grids.cuda())
    torch.testing.assert_close(v_cuda.cpu(), v_cpu, rtol=0, atol=1e-7)
    (i_cpu, p_cpu), (i_cuda, p_cuda) = carry_tables(v_cpu, grids, 0.5), carry_tables(v_cuda, grids.cuda(), 0.5)
    torch.testing.assert_close(p_cuda.cpu(), p_cpu, rtol=1e-5, atol=1e-6)
    assert (i_cuda.cpu() == i_cpu).float().mean() > 0.999


def test_bench_flow_json(capsys):
    bench_main(["flow", "--sizes", "8", "10", "--generators", "blobs", "tunnels", "--maps", "2", "--repeats", "1",
                "--scipy-sizes", "8", "10"])
    result = json.loads(capsys.readouterr().out)
    assert result["benchmark"] == "flow" and "cpu_model" in result["machine"]
    rows = result["results"]
    assert [(r["generator"], r["size"]) for r in rows] == [("blobs", 8), ("blobs", 10), ("tunnels", 8), ("tunnels", 10)]
    for r in rows:
        assert r["maps"] == 2 and r["solve_s_per_map"] > 0 and r["tables_s_per_map"] > 0
        assert r["max_divergence"] <= 1e-6 and r["max_abs_pressure_difference_vs_spsolve"] <= 1e-9
        assert 0 < r["moving_share"] <= 1 and 0 <= r["toward_t_share"] <= 1
        assert r["spsolve_s_per_map"] > 0 and r["jacobi_cg_s_per_map"] > 0
        assert "drift_cost_s_per_map" not in r


def test_bench_flow_times_the_drift_aware_field_beside_the_deterministic_one(capsys):
    """--drift-cost: drift_track's per-episode field and the deterministic one, on the same map and target."""
    bench_main(["flow", "--sizes", "8", "--generators", "tunnels", "--maps", "2", "--repeats", "1", "--scipy-sizes",
                "--drift-cost", "--brownian", "0.2", "--actuation-error", "0.1"])
    result = json.loads(capsys.readouterr().out)
    assert (result["brownian"], result["actuation_error"], result["moves"]) == (0.2, 0.1, "paper12")
    (row,) = result["results"]
    assert 0 < row["drift_cost_s_per_map"] <= row["drift_cost_s_max"] and row["deterministic_cost_s_per_map"] > 0
    with pytest.raises(SystemExit):
        bench_main(["flow", "--sizes", "8", "--drift-cost", "--brownian", "1.5"])
    assert "--brownian and --actuation-error are probabilities" in capsys.readouterr().err
