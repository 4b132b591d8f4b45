"""The structured map generators (swarm_ppo/structured.py): every free voxel reachable from (0,0,0), checked by an
independent graph search; the structure each promises; seeded; and the data-set pipeline and config around them."""

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from swarm_ppo.core.config import ConfigError, DataConfig, EnvConfig, validate
from swarm_ppo.maps.dataset import generate
from swarm_ppo.maps.structured import structured_obstacles
from tests.test_train import compose_config

SIZES = [(10, 10, 10), (20, 20, 20), (12, 9, 15), (33, 17, 24)]


def free_components(grid: np.ndarray) -> np.ndarray:
    """Component label of every voxel of the face-adjacency graph of the free voxels (obstacles: their own)."""
    index = np.arange(grid.size).reshape(grid.shape)
    rows, cols = [], []
    for axis in range(3):
        a = [slice(None)] * 3
        b = [slice(None)] * 3
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        both_free = ~grid[tuple(a)] & ~grid[tuple(b)]
        rows.append(index[tuple(a)][both_free])
        cols.append(index[tuple(b)][both_free])
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(grid.size, grid.size))
    return connected_components(graph, directed=False)[1].reshape(grid.shape)


@pytest.mark.parametrize("generator", ["rooms", "tunnels"])
@pytest.mark.parametrize("size", SIZES)
def test_every_free_voxel_is_reachable_from_the_start_corner(generator, size):
    maps = structured_obstacles(np.random.default_rng(1), 12, size, generator)
    assert maps.shape == (12, *size) and maps.dtype == bool
    for grid in maps:
        assert not grid[0, 0, 0] and not grid[-1, -1, -1]
        labels = free_components(grid)
        assert (labels[~grid] == labels[0, 0, 0]).all()  # no sealed pocket, and t is in the start's component
        assert 0 < grid.mean() < 1


def test_rooms_have_floor_slabs_walls_and_doors():
    for grid in structured_obstacles(np.random.default_rng(2), 20, (20, 20, 20), "rooms"):
        blocked = grid.mean((0, 1))  # (Z,) share of each horizontal plane that is obstacle
        # a slab is whole but for its shafts (<= 2 of <= 2x2 voxels) and at most one corner voxel
        slabs = np.flatnonzero(blocked >= 1 - 9 / 400)
        assert 1 <= len(slabs) and (np.diff(slabs) >= 4).all()  # >= 3 free layers between two slabs
        assert blocked.min() < 0.9  # the storeys themselves are mostly room


def test_tunnels_are_thin_passages_with_free_chambers_at_both_ends():
    for grid in structured_obstacles(np.random.default_rng(3), 20, (20, 20, 20), "tunnels"):
        assert not grid[:3, :3, :3].any() and not grid[-3:, -3:, -3:].any()
        assert grid.mean() > 0.8  # solid tissue around the vessels


@pytest.mark.parametrize("generator", ["rooms", "tunnels"])
def test_the_same_seed_gives_the_same_maps(generator):
    a, b, c = (structured_obstacles(np.random.default_rng(s), 5, (14, 14, 14), generator) for s in (7, 7, 8))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize("generator", ["rooms", "tunnels", "mixed"])
def test_data_sets_of_structured_maps_carry_their_optimal_paths(generator):
    data, env = DataConfig(size=[16, 16, 16], generator=generator, num_maps=6), EnvConfig(num_particles=3)
    maps = generate(data, env)
    assert maps.num_maps == 6 and maps.meta["data"]["generator"] == generator
    for grid, path, length in zip(maps.obstacles, maps.paths, maps.path_lengths, strict=True):
        voxels = path[:length].astype(int)
        assert (voxels[0] == 0).all() and (voxels[-1] == 15).all()
        assert not grid[voxels[:, 0], voxels[:, 1], voxels[:, 2]].any()  # the path keeps to free space
        assert (np.abs(np.diff(voxels, axis=0)).max(1) == 1).all()  # one move per step


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mixed_data_sets_hold_every_kind_in_about_equal_shares(seed):
    # The kinds are told apart by obstacle density, which does not overlap at 10^3 with exp1's blobs: blobs
    # <= 8 objects of <= 3 voxels (<= 2.4%); over 3,000 maps each, rooms 9.2-63.5%, tunnels 65.3-92.7%.
    maps = generate(DataConfig(generator="mixed", num_maps=60, seed=seed), EnvConfig(num_particles=2))
    density = maps.obstacles.mean(axis=(1, 2, 3))
    kinds = np.digitize(density, [0.025, 0.645])  # 0 blobs, 1 rooms, 2 tunnels
    assert all(8 <= count <= 32 for count in np.bincount(kinds, minlength=3)), np.bincount(kinds)  # 20 expected


@pytest.mark.parametrize("overrides, needle", [
    (["data.generator=caves"], "data.generator='caves' is not allowed; choose one of blobs, rooms, tunnels, mixed"),
    (["data.generator=rooms", "data.path=some.npz"], "data.generator=rooms generates maps, data.path loads them"),
])
def test_bad_generator_settings_are_refused(overrides, needle):
    with pytest.raises(ConfigError, match=needle):
        validate(compose_config(*overrides))
