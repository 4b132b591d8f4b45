"""Real voxel maps: .3dmap and .npy readers against hand-written files, crop and max-pool by hand,
data sets identical to dataset.generate on the same grids, refusals, and docs/maps.md as written."""

import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from swarm_ppo.core.config import Config, ConfigError, DataConfig, EnvConfig, EvalConfig, LoggerConfig
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.maps import dataset, volumes
from swarm_ppo.maps.dataset import DatasetError
from swarm_ppo.maps.volumes import MapFileError

ROOT = Path(__file__).resolve().parent.parent


def write(tmp_path, text, name="a.3dmap"):
    path = tmp_path / name
    path.write_text(text)
    return path


# ---------------------------------------------------------------- .3dmap
def test_3dmap_good_file_is_lenient_about_blank_lines_and_spaces(tmp_path):
    path = write(tmp_path, "\n  voxel   4 3 2  \n0 0 1\n\n   3\t2 0\n1 1 1\r\n1 1 1\n\n")
    volume = volumes.load_volume(path)
    expected = np.zeros((4, 3, 2), dtype=bool)
    expected[0, 0, 1] = expected[3, 2, 0] = expected[1, 1, 1] = True  # (1,1,1) listed twice: blocked once
    assert volume.dtype == bool and volume.shape == (4, 3, 2)
    np.testing.assert_array_equal(volume, expected)


def test_3dmap_header_only_is_an_empty_map(tmp_path):
    assert not volumes.load_volume(write(tmp_path, "voxel 2 2 2\n")).any()


@pytest.mark.parametrize("text, line, why", [
    ("", 1, "expected the header 'voxel X Y Z', the file is empty"),
    ("\n\n", 1, "the file is empty"),
    ("voxels 4 4 4\n", 1, "expected the header 'voxel X Y Z' with three positive integers, got 'voxels 4 4 4'"),
    ("\n\nvoxel 4 4\n", 3, "got 'voxel 4 4'"),
    ("voxel 4 0 4\n", 1, "three positive integers"),
    ("voxel 4 4 4.5\n", 1, "three positive integers"),
    ("voxel 4 4 4\n1 1 1\n4 5\n", 3, "expected three integers 'x y z', got '4 5'"),
    ("voxel 4 4 4\n1 2 x\n", 2, "got '1 2 x'"),
    ("voxel 4 4 4\n\n1 2 3 0\n", 3, "got '1 2 3 0'"),
    ("voxel 4 4 4\n1.0 2 3\n", 2, "expected three integers"),
    ("voxel 4 4 4\n0 0 0\n\n0 4 0\n", 4, "voxel (0, 4, 0) lies outside the 4x4x4 map"),
    ("voxel 4 4 4\n-1 0 0\n", 2, "voxel (-1, 0, 0) lies outside"),
])
def test_3dmap_errors_name_file_line_and_reason(tmp_path, text, line, why):
    path = write(tmp_path, text)
    with pytest.raises(MapFileError) as err:
        volumes.load_volume(path)
    message = str(err.value)
    assert message.startswith(f"{path}:{line}: ")
    assert why in message
    assert isinstance(err.value, ValueError)


def test_3dmap_binary_and_missing_files(tmp_path):
    binary = tmp_path / "b.3dmap"
    binary.write_bytes(b"\xff\xfe\x00voxel")
    with pytest.raises(MapFileError, match="not a text file"):
        volumes.load_volume(binary)
    with pytest.raises(MapFileError, match="no such file"):
        volumes.load_volume(tmp_path / "missing.3dmap")
    with pytest.raises(MapFileError, match="unknown map file type '.vox'"):
        volumes.load_volume(tmp_path / "a.vox")


def test_3dmap_save_load_round_trip(tmp_path):
    volume = np.random.default_rng(0).random((5, 3, 4)) < 0.3
    np.testing.assert_array_equal(volumes.load_volume(volumes.save_3dmap(volume, tmp_path / "r.3dmap")), volume)


def test_3dmap_reader_matches_pythons_own_parse_on_a_large_file(tmp_path):
    rng = np.random.default_rng(4)
    volume = rng.random((64, 50, 40)) < 0.2
    voxels = np.argwhere(volume)
    rng.shuffle(voxels)  # any order; a voxel listed twice is blocked once
    lines = [f"{x}{rng.choice([' ', '  ', chr(9)])}{y} {z}" for x, y, z in np.concatenate([voxels, voxels[:50]])]
    breaks = rng.choice(["\n", "\r\n", "\r", "\n\n"], size=len(lines))
    path = tmp_path / "big.3dmap"
    path.write_bytes(("voxel 64 50 40\n" + "".join(a + b for a, b in zip(lines, breaks, strict=True))).encode())
    reference = np.zeros(volume.shape, bool)
    parsed = np.array([line.split() for line in lines], dtype=np.int64)  # Python's own parse of the same lines
    reference[tuple(parsed.T)] = True
    np.testing.assert_array_equal(volumes.load_volume(path), reference)
    np.testing.assert_array_equal(reference, volume)


def test_3dmap_line_numbers_count_every_kind_of_line_break(tmp_path):
    path = write(tmp_path, "voxel 4 4 4\r\n1 1 1\r2 2 2\n\r\n3 3\n")
    with pytest.raises(MapFileError, match=r"a\.3dmap:5: expected three integers 'x y z', got '3 3'"):
        volumes.load_volume(path)


def test_3dmap_save_writes_the_format_by_hand(tmp_path):
    volume = np.zeros((11, 2, 3), bool)
    volume[10, 1, 2] = volume[0, 0, 0] = volume[3, 1, 0] = True
    assert volumes.save_3dmap(volume, tmp_path / "h.3dmap").read_text() == "voxel 11 2 3\n0 0 0\n3 1 0\n10 1 2\n"
    empty = volumes.save_3dmap(np.zeros((2, 2, 2), bool), tmp_path / "e.3dmap")
    assert empty.read_text() == "voxel 2 2 2\n" and not volumes.load_volume(empty).any()


def test_map_size_limit_is_checked_before_allocating(tmp_path, monkeypatch):
    # 10^15 voxels: an attempt to allocate would raise MemoryError, not this message
    path = write(tmp_path, "voxel 100000 100000 100000\n1 1 1\n")
    with pytest.raises(MapFileError, match=re.escape(f"{path}:1: the header's 100000x100000x100000 map has "
                                                     "1,000,000,000,000,000 voxels, more than the limit of "
                                                     "1,073,741,824 (volumes.MAX_MAP_VOXELS)")):
        volumes.load_volume(path)
    monkeypatch.setattr(volumes, "MAX_MAP_VOXELS", 63)
    np.save(tmp_path / "v.npy", np.zeros((4, 4, 4), bool))
    with pytest.raises(MapFileError, match=r"v\.npy: the 4x4x4 map has 64 voxels, more than the limit of 63"):
        volumes.load_volume(tmp_path / "v.npy")
    with pytest.raises(MapFileError, match="more than the limit of 63"):
        volumes.load_volume(write(tmp_path, "voxel 4 4 4\n"))


def test_oversized_map_in_evaluate_is_one_line_exit_2(tmp_path):
    path = write(tmp_path, "voxel 100000 100000 100000\n1 1 1\n")
    done = subprocess.run([sys.executable, "-m", "swarm_ppo.evaluate", f"eval.maps={path}", "eval.controller=corner",
                           f"hydra.run.dir={tmp_path / 'run'}"], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"error: {path}:1: the header's 100000x100000x100000 map has 1,000,000,000,000,000 voxels, more than the "
        "limit of 1,073,741,824 (volumes.MAX_MAP_VOXELS)"]


# ---------------------------------------------------------------- .npy
def test_npy_round_trip_bool_and_01_integers(tmp_path):
    volume = np.random.default_rng(1).random((4, 5, 6)) < 0.4
    np.save(tmp_path / "b.npy", volume)
    np.save(tmp_path / "i.npy", volume.astype(np.uint8))
    for name in ("b.npy", "i.npy"):
        loaded = volumes.load_volume(tmp_path / name)
        assert loaded.dtype == bool
        np.testing.assert_array_equal(loaded, volume)


@pytest.mark.parametrize("array, why", [
    (np.zeros((3, 3), dtype=bool), "expected a 3-D (X, Y, Z) array, got shape (3, 3)"),
    (np.zeros((3, 0, 3), dtype=bool), "got shape (3, 0, 3)"),
    (np.full((2, 2, 2), 0.5), "expected a boolean or 0/1 integer array, got dtype float64"),
    (np.array([0, 1, 2, 1, 0, 0, 1, 1]).reshape(2, 2, 2), "holds the value 2"),
])
def test_npy_errors(tmp_path, array, why):
    np.save(tmp_path / "v.npy", array)
    with pytest.raises(MapFileError, match=re.escape(why)):
        volumes.load_volume(tmp_path / "v.npy")


def test_npy_truncated_file(tmp_path):
    np.save(tmp_path / "v.npy", np.zeros((8, 8, 8), dtype=bool))
    (tmp_path / "t.npy").write_bytes((tmp_path / "v.npy").read_bytes()[:100])
    with pytest.raises(MapFileError, match=r"t\.npy: unreadable"):
        volumes.load_volume(tmp_path / "t.npy")


# ---------------------------------------------------------------- crop and down-sample
def test_max_pool_downsample_by_hand():
    fine = np.zeros((4, 6, 2), dtype=bool)
    fine[1, 0, 0] = True  # -> coarse (0, 0, 0)
    fine[3, 5, 1] = True  # -> coarse (1, 1, 0)
    fine[2, 2, 0] = True  # -> coarse (1, 0, 0)
    coarse = volumes.downsample(fine, (2, 2, 1))  # factors 2, 3, 2
    expected = np.array([[[True], [False]], [[True], [True]]])
    np.testing.assert_array_equal(coarse, expected)
    np.testing.assert_array_equal(volumes.downsample(fine, fine.shape), fine)  # factor 1 is the identity


def test_downsample_needs_integer_factors():
    with pytest.raises(ConfigError, match=r"size=\[3, 2, 1\] cannot be reached from the \[4, 6, 2\] volume"):
        volumes.downsample(np.zeros((4, 6, 2), dtype=bool), (3, 2, 1))
    with pytest.raises(ConfigError, match="cannot be reached"):
        volumes.downsample(np.zeros((4, 6, 2), dtype=bool), (8, 6, 2))


def test_crop_box_and_prepare():
    volume = np.random.default_rng(2).random((6, 7, 8)) < 0.5
    np.testing.assert_array_equal(volumes.crop_box(volume, (1, 2, 3, 4, 2, 5)), volume[1:5, 2:4, 3:8])
    np.testing.assert_array_equal(volumes.prepare(volume, crop=(1, 2, 0, 4, 4, 8), size=(2, 2, 4)),
                                  volumes.downsample(volume[1:5, 2:6, :], (2, 2, 4)))
    np.testing.assert_array_equal(volumes.prepare(volume.astype(np.uint8)), volume)
    for box in ((0, 0, 0, 7, 1, 1), (-1, 0, 0, 2, 2, 2), (0, 0, 0, 0, 1, 1)):
        with pytest.raises(ConfigError, match="does not fit the"):
            volumes.crop_box(volume, box)
    with pytest.raises(ConfigError, match="must be six integers"):
        volumes.crop_box(volume, (0, 0, 0))


# ---------------------------------------------------------------- data sets
@pytest.mark.parametrize("planner, footprint, moves",
                         [("astar", [1, 1, 1], "paper12"), ("dijkstra", [2, 1, 1], "face6")])
def test_mapset_equals_generate_on_the_same_grids(planner, footprint, moves):
    data = DataConfig(size=[8, 7, 6], num_maps=12, planner=planner, footprint=footprint, seed=5)
    env = EnvConfig(num_particles=3, moves=moves)
    generated = dataset.generate(data, env)
    built = dataset.mapset_from_volumes(list(generated.obstacles), data, env)
    for name in ("obstacles", "paths", "path_lengths", "starts"):
        np.testing.assert_array_equal(getattr(built, name), getattr(generated, name), err_msg=name)
    assert built.meta["sources"] == [f"volume {i}" for i in range(12)]
    assert {k: v for k, v in built.meta.items() if k != "sources"} == generated.meta


def test_mapset_refuses_unusable_maps():
    data, env = DataConfig(size=[5, 5, 5]), EnvConfig(num_particles=2, start_box=1)
    grid = np.zeros((5, 5, 5), dtype=bool)
    corner = grid.copy()
    corner[4, 4, 4] = True
    with pytest.raises(DatasetError, match=r"scan\.npy: \(4, 4, 4\) blocked; the start \(0,0,0\) and the target"):
        dataset.mapset_from_volumes([grid, corner], data, env, names=["ok.npy", "scan.npy"])
    cleared = dataset.mapset_from_volumes([corner], data, env, clear_corners=True)
    assert not cleared.obstacles[0, 4, 4, 4] and corner[4, 4, 4]  # the caller's array is not edited
    wall = grid.copy()
    wall[2] = True
    with pytest.raises(DatasetError, match=r"volume 0: no path \(0,0,0\) -> \(4, 4, 4\) with env.moves='paper12'"):
        dataset.mapset_from_volumes([wall], data, env)
    crowded = grid.copy()
    crowded[:2, :2, :2] = True
    crowded[0, 0, 0] = False
    with pytest.raises(DatasetError, match=r"1 free cells in the start box \{0..1\}\^3, fewer than env.num_parti"):
        dataset.mapset_from_volumes([crowded], data, env)
    with pytest.raises(DatasetError, match=r"must have data.size=\[5, 5, 5\].*volume 0 \[6, 5, 5\]"):
        dataset.mapset_from_volumes([np.zeros((6, 5, 5), dtype=bool)], data, env)


def test_mapset_from_source_directory_saves_and_runs(tmp_path):
    rng = np.random.default_rng(3)
    fine = [rng.random((20, 20, 20)) < 0.002 for _ in range(2)]
    for f in fine:
        f[:2, :2, :2] = f[-2:, -2:, -2:] = False  # the coarse corners stay free
    np.save(tmp_path / "b.npy", fine[1])
    volumes.save_3dmap(fine[0], tmp_path / "a.3dmap")
    (tmp_path / "notes.txt").write_text("not a map")
    data, env = DataConfig(size=[10, 10, 10]), EnvConfig()
    maps = dataset.mapset_from_source(tmp_path, data, env)
    assert maps.meta["sources"] == [str(tmp_path / "a.3dmap"), str(tmp_path / "b.npy")]
    np.testing.assert_array_equal(maps.obstacles, [volumes.downsample(f, (10, 10, 10)) for f in fine])
    loaded = dataset.load(dataset.save(maps, tmp_path / "maps.npz"))
    np.testing.assert_array_equal(loaded.paths, maps.paths)
    swarm = SwarmEnv(env, loaded, num_envs=2)
    swarm.reset()
    swarm.step(torch.zeros(2, dtype=torch.long))
    (tmp_path / "empty").mkdir()
    with pytest.raises(MapFileError, match=r"empty: the directory holds no \.npy or \.3dmap files"):
        dataset.mapset_from_source(tmp_path / "empty", data, env)


def test_crop_and_size_errors_name_the_file(tmp_path):
    np.save(tmp_path / "a.npy", np.zeros((20, 20, 20), bool))
    np.save(tmp_path / "b.npy", np.zeros((20, 20, 12), bool))
    with pytest.raises(ConfigError, match=re.escape(f"{tmp_path / 'b.npy'}: data.size=[10, 10, 10] cannot be "
                                                    "reached from the [20, 20, 12] volume")):
        dataset.mapset_from_source(tmp_path, DataConfig(size=[10, 10, 10]), EnvConfig())
    with pytest.raises(ConfigError, match=re.escape(f"{tmp_path / 'b.npy'}: data.crop=[0, 0, 0, 14, 14, 14] does "
                                                    "not fit the [20, 20, 12] volume")):
        dataset.mapset_from_source(tmp_path, DataConfig(size=[7, 7, 7]), EnvConfig(), crop=[0, 0, 0, 14, 14, 14])


def test_real_map_evaluation_labels_and_the_map_count_warning(tmp_path, capsys):
    from swarm_ppo.evaluation import evaluate

    simple = ROOT / "tests" / "data" / "Simple.3dmap"
    config = Config(data=DataConfig(size=[10, 13, 10], crop=[0, 0, 0, 100, 130, 100]),
                    eval=EvalConfig(controller="corner", maps=str(simple), num_maps=5, out=str(tmp_path / "e.json")),
                    logger=LoggerConfig(progress=False))
    result = evaluate.evaluate(config, run_dir=tmp_path)
    captured = capsys.readouterr()
    assert "warning: eval.num_maps=5 but eval.maps=" in captured.err and "holds 1 map(s); evaluating 1" in captured.err
    assert result["rows"][0]["setting"] == "Simple.3dmap crop 0,0,0,100,130,100 -> 10x13x10"
    assert result["rows"][0]["summary"]["episodes"] == 1
    assert "Simple.3dmap crop 0,0,0,100,130,100 -> 10x13x10" in captured.out
    many = dataset.MapSet(np.zeros((1, 2, 2, 2), bool), np.zeros((1, 1, 3), np.int16), np.ones(1, np.int32),
                          np.zeros((1, 1, 3), np.int16), {"sources": [f"d/m{i}.npy" for i in range(5)]})
    folder = dataclasses.replace(config, data=DataConfig(size=[2, 2, 2]), eval=EvalConfig(maps="d"))
    assert evaluate.setting_name(folder, many) == "m0.npy, m1.npy, m2.npy +2 more -> 2x2x2"
    npz = dataclasses.replace(config, eval=EvalConfig(maps="held_out.npz"))
    assert evaluate.setting_name(npz, many) == "held_out.npz (10x13x10)"
    generated = dataclasses.replace(config, eval=EvalConfig())
    assert evaluate.setting_name(generated) == "10x13x10 <= 8 obst. of <= 3"
    rooms = dataclasses.replace(generated, data=DataConfig(size=[12, 12, 12], generator="rooms"))
    assert evaluate.setting_name(rooms) == "12x12x12 rooms"  # a structured generator has no blob settings


# ---------------------------------------------------------------- docs/maps.md runs as written
def test_maps_doc_runs(tmp_path, monkeypatch, capsys):
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "maps.md").read_text(), re.S)
    assert len(blocks) == 1
    monkeypatch.chdir(tmp_path)
    threads = torch.get_num_threads()
    try:
        exec(compile(blocks[0], "docs/maps.md", "exec"), {"__name__": "docs_maps"})
    finally:
        torch.set_num_threads(threads)  # the doc sets one thread for its training run
    out = capsys.readouterr().out
    assert "scans kept" in out and "path-following baseline: all particles delivered on" in out
    assert (tmp_path / "vessels.npz").is_file() and (tmp_path / "runs/vessels/checkpoints/latest.pt").is_file()
