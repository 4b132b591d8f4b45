"""Map generator invariants, data set file round trip and rejection of bad files, fingerprints, the
feasibility check and the progress bar of generation."""

import dataclasses
import json

import numpy as np
import pytest
from scipy.ndimage import label

from swarm_ppo.core.config import DataConfig, EnvConfig
from swarm_ppo.core.moves import MOVES
from swarm_ppo.maps import dataset
from swarm_ppo.maps.blobs import grow_blobs, random_obstacles
from swarm_ppo.planning.pathfinding import walkable_mask
from tests.test_pathfinding import reference_distance

FACE_STRUCTURE = np.array([[[0, 0, 0], [0, 1, 0], [0, 0, 0]], [[0, 1, 0], [1, 1, 1], [0, 1, 0]],
                           [[0, 0, 0], [0, 1, 0], [0, 0, 0]]])


def test_blobs_are_connected_with_drawn_sizes():
    rng = np.random.default_rng(0)
    sizes = rng.integers(1, 7, size=300)
    blobs = grow_blobs(rng, sizes, (5, 4, 6), 6)
    for blob, size in zip(blobs, sizes, strict=True):
        grid = np.zeros((5, 4, 6), dtype=bool)
        grid[tuple(blob[:size].T)] = True
        assert grid.sum() == size  # distinct voxels
        assert label(grid, structure=FACE_STRUCTURE)[1] == 1  # one 6-connected component


def test_random_obstacles_bounds():
    rng = np.random.default_rng(1)
    grids = random_obstacles(rng, 400, (10, 10, 10), max_obstacles=8, min_size=2, max_size=3)
    assert not grids[:, 0, 0, 0].any() and not grids[:, 9, 9, 9].any()
    counts = grids.sum((1, 2, 3))
    assert counts.min() >= 2 and counts.max() <= 8 * 3  # at least one blob of >= 2, at most 8 of 3
    assert len(np.unique(counts)) > 5


@pytest.mark.parametrize("planner", ["astar", "dijkstra"])
def test_generated_paths_are_optimal_and_followable(planner):
    data = DataConfig(size=[8, 7, 6], num_maps=40, max_obstacles=25, max_obstacle_size=5, planner=planner,
                      footprint=[1, 2, 1])
    env = EnvConfig(num_particles=3, start_box=2, moves="paper12")
    ms = dataset.generate(data, env, seed=5)
    moves = {tuple(m) for m in MOVES["paper12"]}
    walk = walkable_mask(ms.obstacles, data.footprint)
    for i in range(ms.num_maps):
        path = ms.paths[i, : ms.path_lengths[i]].astype(np.int64)
        assert tuple(path[0]) == (0, 0, 0) and tuple(path[-1]) == (7, 6, 5)
        assert {tuple(d) for d in np.diff(path, axis=0)} <= moves
        assert walk[i][tuple(path.T)].all()
        assert len(path) - 1 == reference_distance(walk[i], MOVES["paper12"], (0, 0, 0), (7, 6, 5))
        starts = ms.starts[i]
        assert tuple(starts[0]) == (0, 0, 0) and len({tuple(s) for s in starts}) == 3
        assert not ms.obstacles[i][tuple(starts.astype(np.int64).T)].any()
    assert ms.path_mask()[np.arange(40), 7, 6, 5].all()


def test_generation_is_seeded():
    data, env = DataConfig(num_maps=20), EnvConfig()
    a, b, c = dataset.generate(data, env, seed=1), dataset.generate(data, env, seed=1), dataset.generate(data, env, 2)
    assert np.array_equal(a.obstacles, b.obstacles) and np.array_equal(a.starts, b.starts)
    assert not np.array_equal(a.obstacles, c.obstacles)


def test_round_trip_and_bad_files(tmp_path):
    ms = dataset.generate(DataConfig(num_maps=10), EnvConfig(), seed=3)
    path = dataset.save(ms, tmp_path / "maps.npz")
    back = dataset.load(path)
    for name in ("obstacles", "paths", "path_lengths", "starts"):
        assert np.array_equal(getattr(ms, name), getattr(back, name))
    assert back.meta["seed"] == 3 and back.meta["data"]["max_obstacles"] == 8
    assert [p.name for p in tmp_path.iterdir()] == ["maps.npz"]  # no temporary file left behind

    raw = path.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(dataset.DatasetError, match="trunc.npz"):
        dataset.load(tmp_path / "trunc.npz")
    flipped = bytearray(raw)
    # flip a byte inside the obstacle array payload, not the zip directory: the checksum must catch it
    offset = raw.index(b"obstacles.npy") + 200
    flipped[offset] ^= 0xFF
    (tmp_path / "flip.npz").write_bytes(bytes(flipped))
    with pytest.raises(dataset.DatasetError, match="flip.npz"):
        dataset.load(tmp_path / "flip.npz")
    np.savez(tmp_path / "foreign.npz", x=np.zeros(3))
    with pytest.raises(dataset.DatasetError, match="not a swarm_ppo.mapset"):
        dataset.load(tmp_path / "foreign.npz")
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(dataset.DatasetError, match="unreadable"):
        dataset.load(tmp_path / "text.npz")
    with pytest.raises(dataset.DatasetError, match="no such file"):
        dataset.load(tmp_path / "missing.npz")


def test_incompatible_data_set(tmp_path):
    ms = dataset.generate(DataConfig(num_maps=5), EnvConfig(), seed=0)
    with pytest.raises(dataset.DatasetError, match="data.size"):
        dataset.check_compatible(ms, DataConfig(size=[20, 20, 20]), EnvConfig(), "x.npz")
    with pytest.raises(dataset.DatasetError, match="env.moves"):
        dataset.check_compatible(ms, DataConfig(), EnvConfig(moves="face6"), "x.npz")


def test_fingerprint_follows_the_content(tmp_path):
    ms = dataset.generate(DataConfig(num_maps=6), EnvConfig(), seed=3)
    same = dataset.generate(DataConfig(num_maps=6), EnvConfig(), seed=3)
    a, b = dataset.fingerprint(ms), dataset.fingerprint(same)
    assert a == b and len(a["map_digests"]) == 6 and len(set(a["map_digests"])) == 6
    with np.load(dataset.save(ms, tmp_path / "maps.npz")) as archive:  # the data set file's own header hash
        assert a["sha256"] == json.loads(archive["header"].tobytes())["sha256"]
    moved = dataclasses.replace(same, starts=same.starts[:, ::-1].copy())  # other start sets, the same grids
    c = dataset.fingerprint(moved)
    assert c["sha256"] != a["sha256"] and c["maps_sha256"] == a["maps_sha256"] and c["map_digests"] == a["map_digests"]
    same.obstacles[4, 5, 5, 5] = ~same.obstacles[4, 5, 5, 5]  # one voxel of map 4
    d = dataset.fingerprint(same)
    assert d["maps_sha256"] != a["maps_sha256"]
    assert [x != y for x, y in zip(d["map_digests"], a["map_digests"], strict=True)] == [False] * 4 + [True, False]


def test_hopeless_settings_fail_after_the_first_round(monkeypatch):
    # A footprint as large as the 4^3 map: one obstacle voxel anywhere leaves no walkable path, so no map is
    # usable, and 1000 of them would take more rounds of resampling than allowed. The first round says so.
    hopeless = DataConfig(size=[4, 4, 4], max_obstacles=3, footprint=[4, 4, 4], num_maps=1000)
    env = EnvConfig(num_particles=1, start_box=1)
    first_rounds = []
    real = dataset._check_feasible
    monkeypatch.setattr(dataset, "_check_feasible", lambda kept, drawn, env: (first_rounds.append((kept, drawn)),
                                                                               real(kept, drawn, env)))
    with pytest.raises(dataset.DatasetError, match=r"0 of the first 1000 random maps had a path .* would take "
                                                   r"about [\d,]+ rounds of resampling, more than 1000"):
        dataset.generate(hopeless, env, seed=0)
    assert first_rounds == [(0, 1000)]  # one round, not 1000
    # a quarter of the maps usable (footprint 3^3): a small first round that kept none by chance is no reason
    # to give up
    first_rounds.clear()
    few = dataclasses.replace(hopeless, footprint=[3, 3, 3], num_maps=4)
    assert dataset.generate(few, env, seed=1).num_maps == 4 and first_rounds == [(0, 4)]


def test_generation_shows_progress(capsys, monkeypatch):
    from swarm_ppo.core.config import Config
    from swarm_ppo.maps.dataset import training_maps

    monkeypatch.setattr(dataset, "PROGRESS_DELAY_S", 0)  # the bar waits a second before it shows; not here
    training_maps(Config(data=DataConfig(num_maps=30)))  # training shows it with logger.progress=true, the default
    err = capsys.readouterr().err
    assert "maps: 100%" in err and "30/30" in err
    dataset.generate(DataConfig(num_maps=30), EnvConfig(), progress=False)
    assert capsys.readouterr().err == ""
