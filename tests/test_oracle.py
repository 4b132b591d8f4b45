"""The joint-state oracle against brute-force enumeration, hand-built maps, the baselines and the env itself."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components

from swarm_ppo.control.baselines import CornerController, FollowPathController, OracleController
from swarm_ppo.core.config import DataConfig, EnvConfig
from swarm_ppo.core.moves import MOVES
from swarm_ppo.env.reference import grid_graph
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.maps.dataset import generate
from swarm_ppo.planning.oracle import solve, transitions
from tests.conftest import make_mapset

FACE6 = {"+x": 0, "-x": 1, "+y": 2, "-y": 3}


def brute_force(obstacles, starts, moves, mode, horizon, target=None, fewest_steps=False):
    """Lexicographically smallest (collisions, steps) over every action sequence of at most `horizon` actions
    that delivers all particles to `target` (default t), or None; fewest_steps: the fewest steps, and the fewest
    collisions among those plans. Plain enumeration: one row per live sequence prefix."""
    upper = np.array(obstacles.shape) - 1
    t = upper if target is None else np.asarray(target)
    pos = np.asarray(starts, dtype=np.int64)[None]  # (M, P, 3)
    delivered = (pos == t).all(-1)
    if delivered.all():
        return 0, 0
    collisions = np.zeros(1, dtype=np.int64)
    best = None
    for depth in range(1, horizon + 1):
        m, p = pos.shape[:2]
        dest = np.clip(pos[:, None] + moves[None, :, None, :], 0, upper)  # (M, A, P, 3)
        active = ~delivered[:, None, :]
        blocked = obstacles[dest[..., 0], dest[..., 1], dest[..., 2]]
        if mode == "pass":
            new = np.where(active[..., None], dest, pos[:, None])
            hit = obstacles[new[..., 0], new[..., 1], new[..., 2]]
        else:
            new = np.where((active & ~blocked)[..., None], dest, pos[:, None])
            hit = active & blocked
        collisions = (collisions[:, None] + hit.sum(-1)).reshape(-1)
        delivered = (delivered[:, None, :] | (new == t).all(-1)).reshape(-1, p)
        pos = new.reshape(-1, p, 3)
        done = delivered.all(1)
        if done.any() and (best is None or collisions[done].min() < best[0]):
            best = int(collisions[done].min()), depth
            if fewest_steps:
                return best
        pos, collisions, delivered = pos[~done], collisions[~done], delivered[~done]
    return best


CASES = [((3, 3, 3), "paper12", 5), ((4, 4, 3), "paper12", 5), ((3, 3, 3), "face6", 7), ((3, 3, 3), "moore26", 3),
         ((2, 3, 4), "edge18", 4)]


def check_against_brute_force(outcomes, obstacles, starts, moves_name, mode, horizon, target=None):
    """The oracle's answer equals plain enumeration's, and its plan delivers in SwarmEnv; `outcomes` counts the
    kind of answer."""
    result = solve(obstacles, starts, MOVES[moves_name], mode, horizon, target=target)
    expected = brute_force(obstacles, starts, MOVES[moves_name], mode, horizon, target)
    assert result.optimal
    if expected is None:
        assert not result.delivered and len(result.actions) == 0
        outcomes["no plan"] += 1
        return
    assert result.delivered and (result.collisions, result.steps) == expected
    if result.steps:  # (a start on the target needs no action, and may hold more particles than free cells)
        assert (result.collisions, result.steps) == replay(obstacles, starts, moves_name, mode, result.actions,
                                                           target)
    outcomes["collisions" if expected[0] else "collision-free"] += 1


@pytest.mark.parametrize("any_target", [False, True])
def test_matches_brute_force_on_tiny_maps(any_target):
    """any_target (env.target): the search relabels the target as its largest voxel; the answers must still be
    those of plain enumeration, and the plans must deliver in the env with that target."""
    rng = np.random.default_rng(int(any_target))
    outcomes = {"no plan": 0, "collision-free": 0, "collisions": 0}
    for _ in range(10 if any_target else 12):
        for shape, moves_name, horizon in CASES:
            for mode in ("pass", "block"):
                obstacles = rng.random(shape) < rng.choice([0.3, 0.6] if any_target else [0.3, 0.5])
                obstacles[0, 0, 0] = False
                target = None
                if any_target:
                    horizon = int(rng.integers(1, horizon + 1))  # short ones leave no plan
                    free = np.argwhere(~obstacles)
                    if mode == "block":  # the env's rule there: starts and target connected to (0,0,0)
                        _, label = connected_components(grid_graph(~obstacles, MOVES[moves_name]), directed=False)
                        free = free[label[np.ravel_multi_index(tuple(free.T), shape)] == label[0]]
                    target = free[rng.integers(len(free))]
                else:
                    obstacles[-1, -1, -1] = False
                starts = rng.integers(0, shape, size=(int(rng.integers(1, 3)), 3))
                if any_target and mode == "block":  # a particle never enters an obstacle there
                    starts = free[rng.integers(len(free), size=len(starts))]
                check_against_brute_force(outcomes, obstacles, starts, moves_name, mode, horizon, target)
    assert min(outcomes.values()) >= 3, outcomes  # every kind of answer was checked


def replay(obstacles, starts, moves_name, mode, actions, target=None):
    """(collisions, steps) of `actions` in SwarmEnv (its target=point at `target`, if given), which must
    terminate exactly at the last action."""
    ms = make_mapset(obstacles[None], [[(0, 0, 0)]], np.asarray(starts)[None])
    point = {} if target is None else {"target": "point", "target_point": [int(c) for c in target]}
    cfg = EnvConfig(num_particles=len(starts), start_box=min(obstacles.shape) - 1, starts="dataset", obstacles=mode,
                    moves=moves_name, max_steps=len(actions) + 1, **point)
    env = SwarmEnv(cfg, ms, num_envs=1)
    env.reset()
    collisions = 0
    for i, a in enumerate(actions):
        _, _, term, _, info = env.step(torch.tensor([int(a)]))
        collisions += int(info.collisions.item())
        assert bool(term) == (i == len(actions) - 1)
    return collisions, len(actions)


@pytest.mark.parametrize("mode", ["pass", "block"])
@pytest.mark.parametrize("moves_name", ["paper12", "edge18"])
def test_single_particle_tables_match_the_env(mode, moves_name):
    # one environment per voxel, each with one particle there, stepped with every action
    rng = np.random.default_rng(1)
    obstacles = rng.random((4, 3, 3)) < 0.4
    obstacles[0, 0, 0] = obstacles[-1, -1, -1] = False
    voxels = np.argwhere(np.ones(obstacles.shape, dtype=bool))  # (V, 3) in flat-index order
    ms = make_mapset(np.repeat(obstacles[None], len(voxels), 0), [[(0, 0, 0)]] * len(voxels), voxels[:, None])
    env = SwarmEnv(EnvConfig(num_particles=1, start_box=0, starts="dataset", obstacles=mode, moves=moves_name),
                   ms, num_envs=len(voxels))
    nxt, hit = transitions(obstacles, MOVES[moves_name], mode)
    for a in range(len(MOVES[moves_name])):
        env.reset()
        _, _, _, _, info = env.step(torch.full((len(voxels),), a))
        reached = np.ravel_multi_index(tuple(env.positions[:, 0].numpy().T), obstacles.shape)
        finished = info.done_index.numpy()  # these reset to their start: their move ended on t
        reached[finished] = len(voxels) - 1
        assert (nxt[:, a] == reached).all()
        assert (hit[:, a] == info.collisions.numpy()).all()


def wall_map():
    obstacles = np.zeros((3, 3, 3), dtype=bool)
    obstacles[1] = True  # the plane x = 1: no gap
    return obstacles


def test_unavoidable_collisions_through_a_wall_in_pass_mode():
    # Every move changes x by at most 1, so each particle stands in the plane x = 1 at least once: >= 2
    # collisions. (1,1,0), (1,0,1), (0,1,1) achieve it: (0,0,0) -> (1,1,0)* -> (2,1,1) -> (2,2,2) and
    # (0,1,0) -> (1,2,0)* -> (2,2,1) -> (2,2,2), and 3 steps is the fewest for (0,0,0) with paper12
    # (max(2, ceil(6 / 2)) = 3).
    result = solve(wall_map(), [(0, 0, 0), (0, 1, 0)], MOVES["paper12"], "pass", 50)
    assert (result.delivered, result.optimal, result.collisions, result.steps) == (True, True, 2, 3)
    assert replay(wall_map(), [(0, 0, 0), (0, 1, 0)], "paper12", "pass", result.actions) == (2, 3)


def test_a_wall_blocks_every_plan_in_block_mode():
    result = solve(wall_map(), [(0, 0, 0)], MOVES["paper12"], "block", 50)
    assert (result.delivered, result.optimal, result.collisions, result.steps) == (False, True, -1, -1)


def detour_map():
    # A 3 x 5 x 1 slab; the wall x = 1 has its only gap at y = 0. From (0,4,0) to t = (2,4,0): straight
    # through the wall is 2 steps and 1 collision; around it is 4 x -y, 2 x +x, 4 x +y = 10 steps, 0 collisions.
    obstacles = np.zeros((3, 5, 1), dtype=bool)
    obstacles[1, 1:] = True
    return obstacles


def test_fewer_collisions_win_over_fewer_steps_within_the_horizon():
    around = solve(detour_map(), [(0, 4, 0)], MOVES["face6"], "pass", 10)
    assert (around.collisions, around.steps, around.optimal) == (0, 10, True)
    assert around.actions.tolist() == [FACE6["-y"]] * 4 + [FACE6["+x"]] * 2 + [FACE6["+y"]] * 4
    through = solve(detour_map(), [(0, 4, 0)], MOVES["face6"], "pass", 9)  # the detour no longer fits
    assert (through.collisions, through.steps, through.optimal) == (1, 2, True)
    assert through.actions.tolist() == [FACE6["+x"]] * 2


def test_horizon_too_short_is_no_delivery():
    result = solve(np.zeros((3, 3, 3), dtype=bool), [(0, 0, 0)], MOVES["paper12"], "pass", 2)  # needs 3
    assert (result.delivered, result.optimal) == (False, True)


def test_budget_exhausted_is_no_plan_and_not_optimal():
    # the zero-collision detour takes 10 expansions; the 1-collision plan is only tried after it
    result = solve(detour_map(), [(0, 4, 0)], MOVES["face6"], "pass", 20, budget=5)
    assert (result.delivered, result.optimal, result.steps, result.expanded) == (False, False, -1, 5)


def test_start_on_target_needs_no_action():
    result = solve(np.zeros((2, 2, 2), dtype=bool), [(1, 1, 1)], MOVES["face6"], "block", 5)
    assert (result.delivered, result.collisions, result.steps) == (True, 0, 0)


def test_bad_input():
    with pytest.raises(ValueError, match="pass, block"):
        solve(wall_map(), [(0, 0, 0)], MOVES["paper12"], "bounce", 10)
    with pytest.raises(ValueError, match="inside the map"):
        solve(wall_map(), [(3, 0, 0)], MOVES["paper12"], "pass", 10)


def episodes(env, controller):
    """Reset and run until every environment finished its first episode: (collisions, steps, terminated)."""
    obs = env.reset()
    b = env.num_envs
    collisions = torch.zeros(b, dtype=torch.long)
    length = torch.zeros(b, dtype=torch.long)
    terminated = torch.zeros(b, dtype=torch.bool)
    running = torch.ones(b, dtype=torch.bool)
    while running.any():
        obs, _, term, trunc, info = env.step(controller(env, obs))
        collisions += info.collisions.long() * running
        length += running.long()
        terminated |= term & running
        running &= ~(term | trunc)
    return collisions, length, terminated


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**16), mode=st.sampled_from(["pass", "block"]), p=st.integers(1, 3))
def test_no_more_collisions_than_the_baselines(seed, mode, p):
    data = DataConfig(size=[5, 5, 5], max_obstacles=12, max_obstacle_size=4, num_maps=6)
    cfg = EnvConfig(num_particles=p, start_box=2, starts="dataset", obstacles=mode, max_steps=25)
    maps = generate(data, cfg, seed=seed)
    oracle = [solve(maps.obstacles[i], maps.starts[i], MOVES["paper12"], mode, 25) for i in range(maps.num_maps)]
    assert all(r.optimal for r in oracle)
    for controller in (CornerController(), FollowPathController()):
        collisions, length, terminated = episodes(SwarmEnv(cfg, maps, num_envs=maps.num_maps), controller)
        for r, c, n, done in zip(oracle, collisions.tolist(), length.tolist(), terminated.tolist(), strict=True):
            if done:
                assert r.delivered and (r.collisions, r.steps) <= (c, n)


def test_oracle_controller_replays_its_plans_in_the_env():
    data = DataConfig(size=[6, 6, 6], max_obstacles=20, max_obstacle_size=4, num_maps=8)
    for mode in ("pass", "block"):
        cfg = EnvConfig(num_particles=3, start_box=2, obstacles=mode, max_steps=30)
        env = SwarmEnv(cfg, generate(data, cfg, seed=5), num_envs=8, seed=1)
        oracle = OracleController()
        plans = []

        def controller(env, obs, oracle=oracle, plans=plans):
            actions = oracle(env, obs)
            if not plans:
                plans.extend(oracle.results)  # the first episodes' plans; later resets replace them
            return actions

        collisions, length, terminated = episodes(env, controller)
        for r, c, n, done in zip(plans, collisions.tolist(), length.tolist(), terminated.tolist(), strict=True):
            assert r.delivered == done
            if done:
                assert (r.collisions, r.steps) == (c, n)


def test_fewest_steps_objective_matches_brute_force():
    """objective="steps" (Min-Gathering): the plan has the fewest steps of all plans, and reports its own
    collisions, which may exceed the fewest-steps plan with the fewest collisions but never undercut it."""
    rng = np.random.default_rng(5)
    shorter = 0
    for _ in range(8):
        for shape, moves_name, horizon in CASES:
            for mode in ("pass", "block"):
                obstacles = rng.random(shape) < 0.4
                obstacles[0, 0, 0] = obstacles[-1, -1, -1] = False
                starts = rng.integers(0, shape, size=(int(rng.integers(1, 3)), 3))
                result = solve(obstacles, starts, MOVES[moves_name], mode, horizon, objective="steps")
                expected = brute_force(obstacles, starts, MOVES[moves_name], mode, horizon, fewest_steps=True)
                if expected is None:
                    assert not result.delivered
                    continue
                assert result.delivered and result.steps == expected[1] and result.collisions >= expected[0]
                if result.steps:
                    assert (result.collisions, result.steps) == replay(obstacles, starts, moves_name, mode,
                                                                       result.actions)
                lexicographic = solve(obstacles, starts, MOVES[moves_name], mode, horizon)
                assert lexicographic.steps >= result.steps
                shorter += lexicographic.steps > result.steps
    assert shorter >= 3  # cases where fewest collisions cost steps: the two objectives differ
    with pytest.raises(ValueError, match="objective='fast' is not allowed"):
        solve(np.zeros((2, 2, 2), dtype=bool), [(0, 0, 0)], MOVES["face6"], "pass", 3, objective="fast")


def one_step(obstacles, starts, move, mode, target):
    """The start set after one move, and its collisions, by brute_force's rules (a particle on the target stays)."""
    pos = np.asarray(starts, dtype=np.int64)
    upper = np.array(obstacles.shape) - 1
    active = ~(pos == target).all(-1)
    dest = np.clip(pos + move, 0, upper)
    blocked = obstacles[dest[:, 0], dest[:, 1], dest[:, 2]]
    if mode == "pass":
        return np.where(active[:, None], dest, pos), int((active & blocked).sum())
    return np.where((active & ~blocked)[:, None], dest, pos), int((active & blocked).sum())


@pytest.mark.parametrize("objective", ["collisions", "steps"])
def test_optimal_first_actions_are_those_of_enumeration(objective):
    """optimal_first_actions: an action is in the set iff plain enumeration from its successor, plus the move itself,
    reaches the enumerated optimum of the start set; the search's own plan begins with one of them. Several actions
    are optimal in many of these states (the set is not one label)."""
    from swarm_ppo.planning.oracle import optimal_first_actions, prepare
    rng = np.random.default_rng(11 + (objective == "steps"))
    fewest_steps = objective == "steps"
    checked = several = 0
    for _ in range(6):
        for shape, moves_name, horizon in CASES:
            for mode in ("pass", "block"):
                moves = MOVES[moves_name]
                obstacles = rng.random(shape) < 0.3
                obstacles[0, 0, 0] = False
                free = np.argwhere(~obstacles)
                target = free[rng.integers(len(free))]
                starts = free[rng.integers(len(free), size=int(rng.integers(1, 3)))]
                allowed = optimal_first_actions(prepare(obstacles, moves, mode, target, objective), starts, horizon)
                best = brute_force(obstacles, starts, moves, mode, horizon, target, fewest_steps)
                if best is None or best[1] == 0:
                    assert allowed is None
                    continue
                expected = np.zeros(len(moves), dtype=bool)
                for a, move in enumerate(moves):
                    after, hit = one_step(obstacles, starts, move, mode, target)
                    rest = brute_force(obstacles, after, moves, mode, horizon - 1, target, fewest_steps)
                    if rest is not None:
                        expected[a] = (1 + rest[1] == best[1]) if fewest_steps else (hit + rest[0], 1 + rest[1]) == best
                np.testing.assert_array_equal(allowed, expected)
                plan = solve(obstacles, starts, moves, mode, horizon, target=target, objective=objective)
                assert allowed[plan.actions[0]]
                checked += 1
                several += int(expected.sum()) > 1
    assert checked >= 20 and several >= 5, (checked, several)
