"""The Moving AI benchmark runner against the benchmark's own published lengths (Simple.3dmap, 200 of its
10,000 scenarios in tests/data), scenario-file errors, the scipy graph against a plain reference, and the
planner benchmark's JSON."""

import json
from pathlib import Path

import numpy as np
import pytest

from swarm_ppo.bench import planner as planner_bench
from swarm_ppo.bench.__main__ import main as bench_main
from swarm_ppo.core.moves import MOVES
from swarm_ppo.maps import scenarios
from swarm_ppo.maps.volumes import load_volume
from swarm_ppo.planning.pathfinding import VoxelPlanner, move_costs
from tests.test_pathfinding import box_is_free

DATA = Path(__file__).resolve().parent / "data"
MAP, SCEN = DATA / "Simple.3dmap", DATA / "Simple.3dmap.3dscen"


def run_cli(capsys, *args) -> tuple[list[str], dict]:
    scenarios.main([str(MAP), str(SCEN), "--no-progress", *args])
    lines = capsys.readouterr().out.splitlines()
    return lines, json.loads(lines[-1])


def test_published_lengths_are_matched(capsys):
    lines, summary = run_cli(capsys)
    assert summary["scenarios"] == 200 and summary["matched"] == 200 and summary["unsolved"] == 0
    assert summary["max_rel_error"] < 1e-8  # the rounding of the published 8 decimals, and of our cost units
    assert 0 < summary["median_ms"] <= summary["p95_ms"] <= summary["max_ms"]
    rows = [line.split() for line in lines[1:-1]]  # line, start x y z, goal x y z, published, ours, error, ms
    assert len(rows) == 200
    published = np.loadtxt(SCEN, skiprows=2)  # an independent read of the file
    np.testing.assert_array_equal([[int(c) for c in r[1:7]] for r in rows], published[:, :6])
    np.testing.assert_array_equal([float(r[7]) for r in rows], published[:, 6])  # published, as printed
    np.testing.assert_allclose([float(r[8]) for r in rows], published[:, 6], rtol=1e-3)  # ours


def test_every_planner_and_a_subset(capsys):
    lines, summary = run_cli(capsys, "--scenarios", "7", "--planner", "dijkstra")
    assert summary["scenarios"] == 7 and summary["matched"] == 7
    # 7 of 200 evenly spaced: scenarios 0, 28, 57, ... at file lines 3 + index
    assert [int(line.split()[0]) for line in lines[1:-1]] == [3 + i * 200 // 7 for i in range(7)]


@pytest.mark.parametrize("search", [("--landmarks", "3"), ("--planner", "jps")])
def test_landmarks_and_jump_points_match_the_published_lengths_too(capsys, search):
    lines, summary = run_cli(capsys, *search)
    assert summary["scenarios"] == 200 and summary["matched"] == 200 and summary["unsolved"] == 0
    assert summary["landmarks"] == (3 if search[0] == "--landmarks" else 0)
    assert summary["planner"] == ("jps" if search[0] == "--planner" else "astar")
    assert summary["max_rel_error"] < 1e-8
    published = np.loadtxt(SCEN, skiprows=2)
    np.testing.assert_allclose([float(line.split()[8]) for line in lines[1:-1]], published[:, 6], rtol=1e-3)


def test_the_paper_cost_model_does_not_reproduce_the_benchmark(capsys):
    _, cut = run_cli(capsys, "--corner-cutting")
    _, moves = run_cli(capsys, "--path-cost", "moves", "--scenarios", "50")
    assert cut["matched"] < 50 and moves["matched"] == 0
    assert cut["max_rel_error"] > 0.01


def test_evenly_spaced():
    assert list(scenarios.evenly_spaced(10, None)) == list(range(10))
    assert list(scenarios.evenly_spaced(10, 4)) == [0, 2, 5, 7]
    picked = scenarios.evenly_spaced(10_000, 300)
    assert len(set(picked)) == 300 and picked.max() < 10_000 and np.diff(picked).max() - np.diff(picked).min() <= 1


@pytest.mark.parametrize("text, line, why", [
    ("", 1, "expected a line 'version 1', then the map's file name"),
    ("version 1\n", 1, "expected a line 'version 1'"),
    ("version 1\nSimple.3dmap\n1 2 3 4 5 6 7.5\n", 3, "expected 'sx sy sz gx gy gz length ratio'"),
    ("version 1\nSimple.3dmap\n\n1 2 3 4 5 x 7.5 1.0\n", 4, "got '1 2 3 4 5 x 7.5 1.0'"),
    ("version 1\nSimple.3dmap\n1 2 3 4 5 6 -7.5 1.0\n", 3, "the length -7.5 must be a finite number >= 0"),
    ("version 1\nSimple.3dmap\n0 0 0 105 0 0 7.5 1.0\n", 3, "goal (105, 0, 0) lies outside the 105x132x105 map"),
    ("version 1\nSimple.3dmap\n50 50 50 0 0 0 7.5 1.0\n", 3, "start (50, 50, 50) is blocked in the map"),
])
def test_scenario_file_errors(tmp_path, capsys, text, line, why):
    scen = tmp_path / "bad.3dscen"
    scen.write_text(text)
    with pytest.raises(SystemExit) as exit_:
        scenarios.main([str(MAP), str(scen), "--no-progress"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"python -m swarm_ppo.scenarios: error: {scen}:{line}: ") and why in err
    assert len(err.splitlines()) == 1


def test_an_oversized_map_header_is_one_line_exit_2(tmp_path, capsys):
    huge = tmp_path / "huge.3dmap"
    huge.write_text("voxel 100000 100000 100000\n1 1 1\n")
    with pytest.raises(SystemExit) as exit_:
        scenarios.main([str(huge), str(SCEN), "--no-progress"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "100000x100000x100000 map has 1,000,000,000,000,000 voxels, more than the limit" in err[0]


def test_csgraph_matches_a_plain_reference():
    rng = np.random.default_rng(2)
    moves = MOVES["moore26"]
    for path_cost, corner_cutting in (("octile", False), ("octile", True), ("moves", False)):
        walkable = rng.random((4, 5, 3)) > 0.3
        graph = planner_bench.csgraph_of(walkable, moves, path_cost, corner_cutting).todok()
        expected = {}
        for u in np.ndindex(*walkable.shape):
            for m, c in zip(moves, move_costs(moves, path_cost), strict=True):
                v = tuple(int(a + b) for a, b in zip(u, m, strict=True))
                if walkable[u] and all(0 <= x < s for x, s in zip(v, walkable.shape, strict=True)) and walkable[v] \
                        and (corner_cutting or box_is_free(walkable, u, v)):
                    expected[(np.ravel_multi_index(u, walkable.shape), np.ravel_multi_index(v, walkable.shape))] = c
        assert dict(graph.items()) == pytest.approx(expected)


def test_random_pairs_are_reachable():
    walkable = ~load_volume(MAP)[40:70, 45:90, 40:70]
    walkable[:, 20] = False  # cut the map in two: pairs come from the larger part only
    pairs = planner_bench.random_pairs(walkable, 30, seed=0)
    planner = VoxelPlanner(walkable, MOVES["moore26"], "octile", corner_cutting=False)
    assert pairs.shape == (30, 6) and (pairs[:, [1, 4]] > 20).all()  # y > 20 is the larger part
    assert all(planner.search(tuple(p[:3]), tuple(p[3:])) is not None for p in pairs)


def test_random_boxes_reach_the_fraction():
    volume = planner_bench.random_boxes((30, 20, 10), 0.25, 4, seed=1)
    assert 0.25 <= volume.mean() < 0.25 + 256 * 4**3 / volume.size
    np.testing.assert_array_equal(volume, planner_bench.random_boxes((30, 20, 10), 0.25, 4, seed=1))


def test_bench_planner_json(capsys, tmp_path):
    bench_main(["planner", "--tile", "1", "2", "1", "--scenarios", "6", "--scipy-side", "12", "--scipy-scenarios",
                "6", "--load-check", "--landmarks", "2", "--out", str(tmp_path / "p.json")])
    result = json.loads(capsys.readouterr().out)
    assert result == json.loads((tmp_path / "p.json").read_text())
    assert result["map_shape"] == [105, 264, 105] and result["whole_map"]["scenarios"] == 6
    assert result["whole_map"]["unsolved"] == 0
    alt = result["whole_map_landmarks"]
    assert alt["landmarks"] == 2 and alt["scenarios"] == 6 and alt["unsolved"] == 0
    assert alt["max_abs_cost_difference_vs_plain"] < 1e-9  # both exact
    assert alt["field_gib"] == pytest.approx(107 * 266 * 107 * 2 * 4 / 2**30, abs=1e-3)
    cube = result["cube"]
    assert cube["shape"] == [12, 12, 12] and cube["scenarios"] == 6
    assert cube["max_abs_cost_difference"] < 1e-6  # ours and scipy agree on the same graph
    assert result["load"]["blocked_voxels"] == 1024 and result["load"]["ours_s"] > 0


def test_bench_planner_runs_jump_point_search_beside_astar(capsys):
    bench_main(["planner", "--tile", "1", "2", "1", "--boxes", "0.1", "--scenarios", "8", "--planner", "jps",
                "--beside", "astar", "--scipy-side", "10", "--scipy-scenarios", "4"])
    result = json.loads(capsys.readouterr().out)
    assert result["planner"] == "jps" and result["jps_setup_s"] > 0
    assert result["whole_map"]["unsolved"] == 0 and result["whole_map_astar"]["scenarios"] == 8
    assert result["whole_map_astar"]["max_abs_cost_difference"] < 1e-9  # both exact on the same scenarios
    assert result["whole_map"]["expanded_median"] < result["whole_map_astar"]["expanded_median"]
    assert result["cube"]["max_abs_cost_difference"] < 1e-6  # JPS on the cube against scipy


def test_jump_point_search_refuses_other_cost_models_in_one_line(capsys):
    with pytest.raises(SystemExit) as exit_info:
        scenarios.main([str(MAP), str(SCEN), "--no-progress", "--planner", "jps", "--path-cost", "moves"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "planner 'jps' needs the 26 moves and path_cost 'octile'" in err[0]
    with pytest.raises(SystemExit) as exit_info:
        scenarios.main([str(MAP), str(SCEN), "--planner", "jps", "--landmarks", "2"])
    assert exit_info.value.code == 2 and "--landmarks applies to --planner astar only" in capsys.readouterr().err
