"""Targets anywhere (env.target, issue 22): the hash that draws random targets against a plain-Python SplitMix64,
the drawn targets against the rules (free, outside the start box, reachable: scipy's connected components), the
batched env with any target against the NumPy reference env step by step, the path term against scipy's BFS, the
cost-to-go to any target against scipy's Dijkstra, a point target on t against the paper's corner, exact resume,
and the one-line errors."""

import dataclasses

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components, shortest_path

from swarm_ppo.core.config import ConfigError, DataConfig, EnvConfig, validate
from swarm_ppo.core.draws import splitmix64
from swarm_ppo.core.moves import MOVES
from swarm_ppo.env.reference import ReferenceSwarmEnv, grid_graph
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.maps import dataset
from swarm_ppo.maps.targets import draw_targets
from swarm_ppo.planning.cost_to_go import cost_to_go
from tests.conftest import make_mapset
from tests.learning import compose_config
from tests.test_nav import reference_cost_to_go


def python_splitmix64(x: int) -> int:
    """SplitMix64 on Python integers, modulo 2^64 (the published constants)."""
    m = (1 << 64) - 1
    x = (x + 0x9E3779B97F4A7C15) & m
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & m
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & m
    return x ^ (x >> 31)


def test_splitmix64_matches_plain_python_bit_for_bit():
    values = [0, 1, 2, 12345, 2**31, 2**62 + 7, 2**63 - 1, -1, -(2**63)]
    ours = splitmix64(torch.tensor(values, dtype=torch.long)).tolist()
    assert [v & ((1 << 64) - 1) for v in ours] == [python_splitmix64(v & ((1 << 64) - 1)) for v in values]
    assert python_splitmix64(0) == 0xE220A8397B1DCDAF  # the first output of SplitMix64 seeded with 0


def test_draw_targets_picks_allowed_voxels_uniformly_and_by_episode_alone():
    allowed = torch.zeros(1, 50, dtype=torch.bool)
    allowed[0, [3, 4, 17, 30, 49]] = True
    episodes = torch.arange(20_000)
    drawn = draw_targets(allowed.expand(len(episodes), 50), seed=7, episode_id=episodes)
    values, counts = drawn.unique(return_counts=True)
    assert values.tolist() == [3, 4, 17, 30, 49]
    # 4,000 expected per voxel; a binomial sd of 57: 5 sd either side
    assert counts.min() > 4000 - 285 and counts.max() < 4000 + 285
    shuffled = torch.randperm(len(episodes), generator=torch.Generator().manual_seed(0))
    again = draw_targets(allowed.expand(len(episodes), 50), seed=7, episode_id=episodes[shuffled])
    assert torch.equal(again, drawn[shuffled])  # the order episodes start in does not matter
    other = draw_targets(allowed.expand(len(episodes), 50), seed=8, episode_id=episodes)
    assert (other != drawn).float().mean() > 0.7  # another seed, other targets (0.8 expected)


def flat_index(voxel, shape) -> int:
    return int(np.ravel_multi_index(tuple(int(c) for c in voxel), shape))


def free_graph_distances(grid: np.ndarray, moves: np.ndarray, source: int) -> np.ndarray:
    """(V,) fewest moves from `source` through free voxels, by scipy's BFS on `reference.grid_graph`."""
    return shortest_path(grid_graph(~grid, moves), unweighted=True, indices=source)


def random_maps(seed: int, n: int, shape=(6, 6, 6), density=0.2) -> np.ndarray:
    rng = np.random.default_rng(seed)
    grids = rng.random((n, *shape)) < density
    grids[:, 0, 0, 0] = False
    return grids


@pytest.mark.parametrize("mode", ["pass", "block"])
def test_random_targets_are_free_outside_the_box_and_reachable(mode):
    grids = random_maps(1, 12, density=0.35)
    grids[:, :2, :2, :2] = False
    cfg = EnvConfig(num_particles=2, start_box=1, target="random", obstacles=mode, max_steps=3)
    env = SwarmEnv(cfg, make_mapset(grids, [[(0, 0, 0)]] * 12, [[(0, 0, 0)] * 2] * 12), num_envs=12, seed=4)
    env.reset()
    seen = []
    for _ in range(15):  # episodes of 3 steps: 5 targets per env
        env.step(torch.randint(0, 12, (12,)))
        seen.append((env.map_index.clone(), env.target.clone(), env.positions.clone()))
    for maps, targets, positions in seen:
        for m, t, pos in zip(maps.tolist(), targets.tolist(), positions.tolist(), strict=True):
            assert not grids[m][tuple(t)] and max(t) > 1  # free and outside {0..1}^3
            if mode == "block":
                _, label = connected_components(grid_graph(~grids[m], MOVES["paper12"]), directed=False)
                shape = grids[m].shape
                assert all(label[flat_index(p, shape)] == label[flat_index(t, shape)] for p in pos)
    assert len({tuple(t) for _, ts, _ in seen for t in ts.tolist()}) > 20  # they do vary


@st.composite
def target_scenarios(draw):
    shape = tuple(draw(st.integers(3, 6)) for _ in range(3))
    n_maps = draw(st.integers(1, 3))
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    obstacles = rng.random((n_maps, *shape)) < draw(st.floats(0.0, 0.4))
    obstacles[:, :3, :3, :3] = False  # the start box {0..1}^3 free, and a way from it to the point (2, 2, 2)
    p = draw(st.integers(1, 3))
    box = [(x, y, z) for x in range(2) for y in range(2) for z in range(2)]
    starts = [[(0, 0, 0)] + [box[1 + j] for j in rng.permutation(7)[: p - 1]] for _ in range(n_maps)]
    target = draw(st.sampled_from(["random", "point"]))
    cfg = EnvConfig(num_particles=p, start_box=1, starts="dataset", moves=draw(st.sampled_from(list(MOVES))),
                    obstacles=draw(st.sampled_from(["pass", "block"])), max_steps=draw(st.integers(1, 12)),
                    delivered_reward=draw(st.sampled_from(["every_step", "once"])), target=target,
                    target_point=[2, 2, 2] if target == "point" else None,
                    obs=draw(st.sampled_from(["paper", "channels"])))
    num_envs = draw(st.integers(1, 4))
    actions = rng.integers(0, len(MOVES[cfg.moves]), size=(draw(st.integers(1, 25)), num_envs))
    return make_mapset(obstacles, [[(0, 0, 0)]] * n_maps, starts), cfg, num_envs, actions


def reference_for(env: SwarmEnv, b: int, ms) -> ReferenceSwarmEnv:
    """The reference env of env row b's episode, with the path term's voxels computed by scipy's BFS: a free
    voxel lies on a shortest path (0,0,0) -> target when its distances to both ends add up to the path's."""
    i, target = int(env.map_index[b]), tuple(env.target[b].tolist())
    grid, moves = ms.obstacles[i], MOVES[env.cfg.moves]
    from_origin = free_graph_distances(grid, moves, 0)
    to_target = free_graph_distances(grid, moves, flat_index(target, grid.shape))
    on_path = np.isclose(from_origin + to_target, from_origin[flat_index(target, grid.shape)]) & ~grid.reshape(-1)
    path = np.argwhere(on_path.reshape(grid.shape))
    ref = ReferenceSwarmEnv(grid, path, moves, env.max_steps, env.cfg.obstacles,
                            delivered_reward=env.cfg.delivered_reward, target=target)
    return ref


def check_obs(obs: torch.Tensor, ref_grid: np.ndarray, ref: ReferenceSwarmEnv, mode: str) -> None:
    """The env's grid against the reference's paper grid; channels: obstacles, counts and path as 0/1 grids."""
    marked = np.zeros_like(ref_grid)
    marked[ref.target] = 1
    np.testing.assert_array_equal(obs[-1].numpy(), marked)  # the target channel
    if mode == "paper":
        np.testing.assert_array_equal(obs[0].numpy(), ref_grid)
        return
    np.testing.assert_array_equal(obs[0].numpy(), ref.obstacles)
    np.testing.assert_array_equal(obs[1].numpy() * 2 + obs[0].numpy(), ref_grid)
    path = np.zeros_like(ref_grid)
    for v in ref.path:
        path[v] = 1
    np.testing.assert_array_equal(obs[2].numpy(), path)


@settings(max_examples=60, deadline=None)
@given(target_scenarios())
def test_batched_step_with_any_target_equals_reference(scenario):
    ms, cfg, num_envs, actions = scenario
    env = SwarmEnv(cfg, ms, num_envs, seed=3)
    obs = env.reset()
    refs = [reference_for(env, b, ms) for b in range(num_envs)]
    for b, ref in enumerate(refs):
        check_obs(obs[b], ref.reset(ms.starts[int(env.map_index[b])]), ref, cfg.obs)
    for row in actions:
        obs, reward, term, trunc, info = env.step(torch.from_numpy(row))
        for b in range(num_envs):
            ref_obs, ref_r, ref_term, ref_trunc, terms = refs[b].step(int(row[b]))
            finished = (info.done_index == b).nonzero()
            check_obs(info.final_obs[finished[0, 0]] if len(finished) else obs[b], ref_obs, refs[b], cfg.obs)
            assert reward[b].item() == pytest.approx(ref_r, abs=1e-3)
            assert (term[b].item(), trunc[b].item()) == (ref_term, ref_trunc)
            assert [info.target[b].item(), info.on_path[b].item(), info.collisions[b].item()] == list(terms[:3])
            if ref_term or ref_trunc:  # the env moved on to its next episode (and target)
                refs[b] = reference_for(env, b, ms)
                check_obs(obs[b], refs[b].reset(ms.starts[int(env.map_index[b])]), refs[b], cfg.obs)


@pytest.mark.parametrize("mode", ["pass", "block"])
def test_cost_to_go_to_any_target_matches_dijkstra(mode):
    grids = random_maps(2, 5, shape=(5, 4, 6), density=0.3)
    targets = torch.tensor([7, 33, 60, 101, 119])
    grids.reshape(5, -1)[np.arange(5), targets.numpy()] = False
    ours = cost_to_go(torch.from_numpy(grids), torch.from_numpy(MOVES["paper12"]), mode, 7.0, targets,
                      maps_per_chunk=2).numpy()
    for g, t in enumerate(targets.tolist()):
        ref = reference_cost_to_go(grids[g], MOVES["paper12"], mode, 7.0, t)
        finite = np.isfinite(ref)
        np.testing.assert_allclose(ours[g][finite], ref[finite])
        assert ours[g][t] == 0.0


def test_ego_views_and_shaping_read_the_episode_targets_field():
    """With a random target each env's views show the cost-to-go to its own target (Dijkstra's), and the
    shaping term telescopes to w * (gamma Phi(s') - Phi(s)) with that field."""
    grids = random_maps(5, 4, density=0.2)
    cfg = EnvConfig(num_particles=3, start_box=1, target="random", obs="ego", reward_potential=1.0,
                    reward_target=0.0, reward_path=0.0, reward_collision=0.0, reward_distance=0.0, max_steps=6)
    ms = make_mapset(grids, [[(0, 0, 0)]] * 4, [[(0, 0, 0)] * 3] * 4)
    env = SwarmEnv(cfg, ms, num_envs=4, seed=11)
    obs = env.reset()
    for _ in range(20):
        fields = [reference_cost_to_go(grids[int(env.map_index[b])], MOVES["paper12"], "pass", 10.0,
                                       flat_index(env.target[b], grids.shape[1:])) for b in range(4)]
        own = np.array([[fields[b][flat_index(p, grids.shape[1:])] for p in env.positions[b].tolist()]
                        for b in range(4)])
        np.testing.assert_allclose(obs[:, :, 4, 0, 0, 0].numpy() * env.max_steps, own, rtol=1e-6)
        delivered = env.positions.eq(env.target[:, None]).all(-1)
        assert torch.equal(obs[:, :, 3, 0, 0, 0] == 0, delivered)
        action = torch.randint(0, 12, (4,))
        obs, reward, term, trunc, info = env.step(action)
        after = np.array([[fields[b][flat_index(p, grids.shape[1:])] for p in
                           (info.final_positions[(info.done_index == b).nonzero()[0, 0]]
                            if b in info.done_index else env.positions[b]).tolist()] for b in range(4)])
        np.testing.assert_allclose(reward.numpy(), -0.99 * after.sum(1) + own.sum(1), rtol=1e-5, atol=1e-4)


def test_point_target_on_t_reproduces_the_corner():
    """target=point at t is the paper's corner for every term that does not read the data set's single path:
    the same views, rewards and episodes with reward_path=0."""
    grids = random_maps(6, 5, density=0.25)
    grids[:, -1, -1, -1] = False
    cfg = EnvConfig(num_particles=3, start_box=1, obs="ego", reward_potential=1.0, reward_path=0.0, max_steps=9)
    ms = make_mapset(grids, [[(0, 0, 0)]] * 5, [[(0, 0, 0)] * 3] * 5)
    corner = SwarmEnv(cfg, ms, num_envs=5, seed=2)
    point = SwarmEnv(dataclasses.replace(cfg, target="point", target_point=[5, 5, 5]), ms, num_envs=5, seed=2)
    assert torch.equal(corner.reset(), point.reset())
    for action in torch.randint(0, 12, (40, 5), generator=torch.Generator().manual_seed(0)):
        a, b = corner.step(action), point.step(action)
        for x, y in zip(a[:4], b[:4], strict=True):
            assert torch.equal(x, y)


def test_state_dict_resumes_random_targets_exactly():
    grids = random_maps(3, 6, density=0.15)
    ms = make_mapset(grids, [[(0, 0, 0)]] * 6, [[(0, 0, 0)] * 2] * 6)
    cfg = EnvConfig(num_particles=2, start_box=2, max_steps=4, target="random", obs="ego", reward_potential=1.0)
    actions = torch.randint(0, 12, (30, 3), generator=torch.Generator().manual_seed(1))
    original = SwarmEnv(cfg, ms, num_envs=3, seed=5)
    original.reset()
    for a in actions[:7]:
        original.step(a)
    copy = SwarmEnv(cfg, ms, num_envs=3, seed=5)
    copy.reset()  # other episodes, targets and tables: all must come from the dict
    copy.step(actions[20])
    copy.load_state_dict(original.state_dict())
    for a in actions[7:]:
        out_a, out_b = original.step(a), copy.step(a)
        for x, y in zip(out_a[:4], out_b[:4], strict=True):
            assert torch.equal(x, y)
        assert torch.equal(original.target, copy.target)


def test_block_mode_start_sets_avoid_cells_cut_off_from_the_origin():
    """With face moves, (1,1,1) is walled in by its six neighbours, three of them in the start box {0..1}^3: a
    random target could never be reached from it, so it is never a start cell; the paper's corner keeps drawing it
    (its start rule is unchanged)."""
    grid = np.zeros((1, 5, 5, 5), dtype=bool)
    cell = (1, 1, 1)
    for d in MOVES["face6"]:
        grid[(0, *(np.array(cell) + d))] = True
    ms = make_mapset(grid, [[(0, 0, 0)]], [[(0, 0, 0)] * 2])
    base = EnvConfig(num_particles=2, start_box=1, obstacles="block", moves="face6", max_steps=1)
    random_target = SwarmEnv(dataclasses.replace(base, target="random"), ms, num_envs=64, seed=0)
    corner = SwarmEnv(base, ms, num_envs=64, seed=0)
    random_target.reset()
    corner.reset()
    assert not random_target.positions.eq(torch.tensor(cell)).all(-1).any()
    assert corner.positions.eq(torch.tensor(cell)).all(-1).any()
    with pytest.raises(ConfigError, match=r"^env\.starts=dataset: the start set of map 0 holds a cell cut off"):
        SwarmEnv(dataclasses.replace(base, target="random", starts="dataset"),
                 make_mapset(grid, [[(0, 0, 0)]], [[(0, 0, 0), cell]]), num_envs=1)


def walled_in_cell_maps(n: int) -> np.ndarray:
    """n copies of a 5^3 map whose cell (1,1,1) of the start box {0..1}^3 face moves cannot leave."""
    grid = np.zeros((5, 5, 5), dtype=bool)
    for d in MOVES["face6"]:
        grid[tuple(np.array((1, 1, 1)) + d)] = True
    return np.repeat(grid[None], n, axis=0)


def test_data_set_start_sets_for_a_target_avoid_cut_off_cells():
    """A data set's start sets (eq. 13) for a target in block mode come from the cells connected to (0,0,0): of
    the four free cells of the start box (1,1,1) is never drawn, where the corner draws it on about a quarter."""
    grids = walled_in_cell_maps(40)
    paths = [np.array([(0, 0, 0)])] * 40
    env = EnvConfig(num_particles=2, start_box=1, obstacles="block", moves="face6", target="random")
    with_target = dataset.assemble(grids, paths, DataConfig(size=[5, 5, 5]), env, seed=0).starts
    corner = dataset.assemble(grids, paths, DataConfig(size=[5, 5, 5]), dataclasses.replace(env, target="corner"),
                              seed=0).starts
    assert not (with_target == (1, 1, 1)).all(-1).any()
    assert (corner == (1, 1, 1)).all(-1).sum() >= 4  # 10 expected; P(< 4) = 0.005 (binomial 40, 1/4)


@pytest.mark.parametrize("overrides, message", [
    (["env.target=middle"], r"^env\.target='middle' is not allowed; choose one of corner, random, point$"),
    (["env.target=point"], r"^env\.target_point=None goes with env\.target=point"),
    (["env.target_point=[1,2,3]"], r"^env\.target_point=\[1, 2, 3\] goes with env\.target=point"),
    (["env.target=point", "env.target_point=[1,2,10]"], r"^env\.target_point=\[1, 2, 10\] must be a voxel"),
    (["env.target=random", "compute.particle_windows=true"], r"^compute\.particle_windows=true needs env\.target="),
    (["env.target=random", "compute.rollout_storage=state"], r"^compute\.rollout_storage=state needs env\.target="),
])
def test_bad_target_settings_are_one_line_errors(overrides, message):
    with pytest.raises(ConfigError, match=message):
        validate(compose_config("experiment=exp1", *overrides))


def test_point_target_on_an_obstacle_is_refused_naming_the_map():
    grids = random_maps(0, 3, density=0.0)
    grids[2, 3, 3, 3] = True
    with pytest.raises(ConfigError, match=r"^env\.target_point=\[3, 3, 3\] is an obstacle on map 2;"):
        SwarmEnv(EnvConfig(target="point", target_point=[3, 3, 3]),
                 make_mapset(grids, [[(0, 0, 0)]] * 3, [[(0, 0, 0)] * 2] * 3), num_envs=1)


def test_gym_env_with_random_targets_marks_and_reports_them():
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    import swarm_ppo.gym  # noqa: F401  (registers SwarmNav-v0)

    env = gymnasium.make("SwarmNav-v0", num_maps=5, num_particles=3, target="random", render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=4)
    assert obs.shape[0] == 2 and tuple(np.argwhere(obs[1])[0]) == tuple(info["target_voxel"])
    first = [info["target_voxel"]]
    for _ in range(60):
        obs, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        if terminated or truncated:
            obs, info = env.reset()
            first.append(info["target_voxel"])
            assert tuple(np.argwhere(obs[1])[0]) == tuple(info["target_voxel"])
    assert env.render().std() > 0
    _, again = env.reset(seed=4)
    assert again["target_voxel"] == first[0]  # reset(seed=s) replays the targets too
    vec = gymnasium.make_vec("SwarmNav-v0", num_envs=4, num_maps=5, num_particles=3, target="random", obs="ego")
    obs, info = vec.reset(seed=1)
    assert info["target_voxel"].shape == (4, 3) and vec.observation_space.contains(obs)


def test_plotted_episode_meets_the_evaluated_target():
    """plot.rollout_trajectory on map i shows the target evaluate meets there (episode number i, same seed)."""
    from swarm_ppo.figures.plot import rollout_trajectory

    grids = random_maps(8, 6, density=0.1)
    ms = make_mapset(grids, [[(0, 0, 0)]] * 6, [[(0, 0, 0), (1, 0, 0)]] * 6)
    cfg = EnvConfig(num_particles=2, start_box=1, target="random", starts="dataset", max_steps=5)
    evaluated = SwarmEnv(cfg, ms, num_envs=6, seed=13)
    evaluated.reset()
    for i in (0, 3, 5):
        episode = rollout_trajectory(ms, lambda env, obs: torch.zeros(1, dtype=torch.long), i, cfg, seed=13)
        assert episode.target.tolist() == evaluated.target[i].tolist() and len(episode.path) == 0


def test_oracle_delivers_to_random_targets_in_evaluation(tmp_path):
    """evaluate with env.target=random: the oracle delivers every swarm on small maps (it plans to each episode's
    target), a random controller rarely; the corner-bound baselines are refused."""
    from swarm_ppo.evaluation.evaluate import evaluate

    base = ["experiment=exp1", "env.target=random", "eval.num_maps=20", "eval.num_envs=20",
            f"eval.out={tmp_path}/e.json"]
    oracle = evaluate(compose_config(*base, "eval.controller=oracle"), tmp_path)
    rate = oracle["rows"][0]["summary"]["reached_all_rate"]["mean"]
    assert rate == 1.0
    randomly = evaluate(compose_config(*base, "eval.controller=random"), tmp_path)
    assert randomly["rows"][0]["summary"]["reached_all_rate"]["mean"] < 0.5
    with pytest.raises(ConfigError, match=r"^eval\.controller=corner steers toward the paper's corner t"):
        evaluate(compose_config(*base, "eval.controller=corner"), tmp_path)


def test_training_with_random_targets_resumes_exactly_and_checkpoints_know_their_target(tmp_path):
    """A run with random targets (ego views and shaping to each episode's target) resumed from a checkpoint logs
    exactly what the whole run logs; its grid-observation twin refuses to run where no target channel exists."""
    from swarm_ppo.learn import checkpoint
    from swarm_ppo.learn.train import train
    from tests.learning import read_metrics

    common = ["experiment=nav1", "env.target=random", "ppo.num_envs=8", "ppo.rollout_steps=16", "ppo.epochs=1",
              "ppo.minibatches=2", "env.max_steps=12", "data.num_maps=16", "logger.progress=false",
              "logger.log_every_episodes=5", "logger.tensorboard=false", "logger.checkpoint_every_iterations=2"]
    train(compose_config(*common, "ppo.total_episodes=50"), tmp_path / "whole")
    first = train(compose_config(*common, "ppo.total_episodes=20"), tmp_path / "split")
    assert 0 < first["episodes"] < 50
    train(compose_config(*common, "ppo.total_episodes=50", f"resume={tmp_path / 'split'}"))
    whole = read_metrics(tmp_path / "whole")
    assert len(whole) >= 8 and read_metrics(tmp_path / "split") == whole

    grid = ["experiment=exp1", "env.target=random", "ppo.total_episodes=8", "ppo.num_envs=8", "ppo.rollout_steps=8",
            "ppo.epochs=1", "ppo.minibatches=2", "data.num_maps=8", "logger.progress=false",
            "logger.tensorboard=false"]
    train(compose_config(*grid), tmp_path / "grid")
    point = dataclasses.asdict(validate(compose_config("experiment=exp1", "env.target=point",
                                                      "env.target_point=[4,4,4]")))
    assert checkpoint.load_policy(tmp_path / "grid", point) is not None  # any target but the corner
    with pytest.raises(checkpoint.CheckpointError, match=r"env\.target: checkpoint random vs run corner"):
        checkpoint.load_policy(tmp_path / "grid", dataclasses.asdict(validate(compose_config("experiment=exp1"))))


def baseline_episodes(cfg: EnvConfig, ms, controller) -> dict:
    from swarm_ppo.evaluation.evaluate import run_episodes

    env = SwarmEnv(cfg, ms, num_envs=ms.num_maps, seed=21)
    return run_episodes(env, controller, ms.num_maps)


@pytest.mark.parametrize("mode", ["pass", "block"])
def test_baselines_for_any_target_deliver_and_never_beat_the_oracle(mode):
    """On small maps with random targets: one particle at a time (static_shortest_path) and collect-pairs deliver
    every swarm given time, compaction too (pass mode), move_to_extremum mostly; none has fewer (collisions, steps)
    than the exact oracle, lexicographically, on a map where the oracle finished."""
    from swarm_ppo.control.baselines import make_baseline

    n = 24
    grids = random_maps(9, n, shape=(4, 4, 4), density=0.2)
    grids[:, :2, :2, :2] = False
    starts = np.array([[(0, 0, 0), (1, 0, 1), (0, 1, 1)]] * n)
    ms = make_mapset(grids, [[(0, 0, 0)]] * n, starts)
    cfg = EnvConfig(num_particles=3, start_box=1, starts="dataset", target="random", obstacles=mode, max_steps=60)
    oracle = make_baseline("oracle", budget=500_000)
    best = baseline_episodes(cfg, ms, oracle)
    assert best["reached_all"].all()
    names = ["static_shortest_path", "collect_pairs", "move_to_extremum"] + (["compaction"] if mode == "pass" else [])
    for name in names:
        got = baseline_episodes(cfg, ms, make_baseline(name))
        if name != "move_to_extremum":
            assert got["reached_all"].all(), name
        else:
            assert got["reached_all"].mean() >= 0.5
        order = np.argsort(got["map_index"])
        mine = np.stack([got["collisions"], got["steps"]], 1)[order]
        theirs = np.stack([best["collisions"], best["steps"]], 1)[np.argsort(best["map_index"])]
        for (c, s), (oc, os_), done in zip(mine, theirs, got["reached_all"][order], strict=True):
            if done:
                assert (c, s) >= (oc, os_), name


def test_collect_pairs_merges_on_the_border_and_compaction_stacks_in_a_corner():
    """Hand-checked: on an empty 4^3 map, particles at (0,0,0) and (0,1,0) merge after one -y push; the compaction
    plan toward target (2,2,2) pushes into (0,0,0) (one diagonal (-1,-1,0)) and then walks (0,0,0) -> (2,2,2),
    three moves with the same-sign diagonals; collect-pairs merges the same two with that diagonal, then walks."""
    from swarm_ppo.planning.gathering import _merge_search, collect_pairs_plan, compaction_plan
    from swarm_ppo.planning.oracle import transitions

    grid = np.zeros((4, 4, 4), dtype=bool)
    nxt, _ = transitions(grid, MOVES["paper12"], "pass", flat_index((2, 2, 2), grid.shape))
    assert _merge_search(nxt.astype(np.int64), 0, flat_index((0, 1, 0), grid.shape)).tolist() == [3]  # -y
    starts = np.array([(0, 0, 0), (1, 1, 0)])
    plan = compaction_plan(grid, starts, (2, 2, 2), MOVES["paper12"], 20)
    assert plan[0] == 7 and len(plan) == 1 + 3  # (-1,-1,0), then (0,0,0) -> (2,2,2) in 3 same-sign moves
    pairs = collect_pairs_plan(grid, starts, np.array((2, 2, 2)), MOVES["paper12"], "pass", 20)
    assert pairs[0] == 7 and len(pairs) == 4


def test_shipped_target1_policy_delivers_anywhere(tmp_path):
    """experiments/models/target1.pt (120,000 episodes with random targets; experiments/targets.md) on 60 held-out
    maps and their targets, env seed 1. The bounds come from runs over env seeds (other targets, other samples) and
    perturbed float rounding (docs/reliability.md, `python experiments/learning_margins.py target1_model`): over
    seeds 0-4 and seed 0 with oneDNN off, one thread and bf16, sampled, every swarm delivered on 1.000 of the maps
    each time, collision-free on 0.933-1.000; greedy delivered 0.983-1.000 (0.960 on 200 maps, seed 0). The bounds
    leave 0.05 / 0.13 / 0.13 of room."""
    from tests.learning import target1_model_outcome

    outcome = target1_model_outcome(tmp_path, "seed=1")
    assert outcome["reached"] >= 0.95 and outcome["free_learned"] >= 0.80, outcome
    assert outcome["reached_greedy"] >= 0.85, outcome


def test_shipped_target5_block_policy_delivers_anywhere(tmp_path):
    """experiments/models/target5_block.pt (the block-mode oracle clone with every optimal action as its label,
    `target5_block_dagger1sets` seed 1; experiments/targets.md) under eval.avoid_revisits on 60 held-out maps and
    their targets, env seed 1. Measured (docs/reliability.md, `python experiments/learning_margins.py
    target5_block_model`): over seeds 0-4 and seed 0 with oneDNN off, one thread and bf16, every swarm delivered
    on 1.000 of the maps, sampled and greedy, each time; refused-move-free on 0.600-0.683 (block mode: a refused
    move is how a swarm gathers, so only a floor far below). The bounds leave 0.05 / 0.05 / 0.20 of room; 200 maps
    without the rule deliver 0.930 greedy."""
    from tests.learning import target5_block_model_outcome

    outcome = target5_block_model_outcome(tmp_path, "seed=1")
    assert outcome["reached"] >= 0.95 and outcome["reached_greedy"] >= 0.95, outcome
    assert outcome["free_learned"] >= 0.40, outcome


def test_kept_routes_give_the_plans_of_fresh_searches(monkeypatch):
    """gathering keeps each map's transitions and single-particle routes between calls (a DAgger round plans from
    every state). Plans made with the cache warmed by other start sets and longer, then shorter, horizons on the
    same maps and targets must equal plans made with every cache emptied first, for compaction and collect-pairs,
    on crowded 10^3 maps (where routes collide and the horizon binds)."""
    from swarm_ppo.planning import gathering

    config = validate(compose_config("experiment=target5", "data.num_maps=6"))
    maps = dataset.training_maps(config)
    rng = np.random.default_rng(0)
    moves = MOVES["paper12"]
    cases = []
    for m in range(6):
        grid = maps.obstacles[m]
        free = np.argwhere(~grid)
        target = free[rng.integers(len(free))]
        for horizon in (50, 30, 18, 12, 9):
            starts = rng.integers(0, 4, (6, 3))
            cases.append((grid, np.where(grid[tuple(starts.T)][:, None], 0, starts), target, horizon))

    def plans():
        out = []
        for grid, starts, target, horizon in cases:
            out.append(gathering.compaction_plan(grid, starts, target, moves, horizon).tolist())
            out.append(gathering.collect_pairs_plan(grid, starts, target, moves, "pass", horizon).tolist())
        return out

    def fresh():
        gathering._ROUTES.clear()
        gathering._TABLES.clear()

    calls = {"route": 0, "search": 0}
    route, search = gathering._route, gathering.search

    def counted(counter, function):
        def call(*args, **kwargs):
            calls[counter] += 1
            return function(*args, **kwargs)
        return call
    monkeypatch.setattr(gathering, "_route", counted("route", route))
    monkeypatch.setattr(gathering, "search", counted("search", search))
    gathering._ROUTES.clear()
    warmed = plans()  # each map's routes first asked for under the longest horizon, then under shorter ones
    # both branches ran: kept routes answered some calls, and others (a kept route longer than the horizon) searched
    assert len(gathering._ROUTES) < calls["search"] < calls["route"], (len(gathering._ROUTES), calls)
    expected = []
    for grid, starts, target, horizon in cases:
        fresh()
        expected.append(gathering.compaction_plan(grid, starts, target, moves, horizon).tolist())
        fresh()
        expected.append(gathering.collect_pairs_plan(grid, starts, target, moves, "pass", horizon).tolist())
    assert warmed == expected
