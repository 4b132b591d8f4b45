"""Drift (env/perturbations.py): the batched env against the plain reference episode by episode, bit for bit, under
every perturbation and both obstacle modes; the hash against a Python restatement; hand-checked cases of each
rule (walls refuse, the target delivers, delivered particles stay); and drift off leaving the paper's step as it
was (docs/drift.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from swarm_ppo.core.config import ConfigError, EnvConfig, validate_env
from swarm_ppo.core.draws import key, uniform
from swarm_ppo.core.moves import MOVES
from swarm_ppo.env import perturbations
from swarm_ppo.env.reference import NEIGHBOURS, Drift, ReferenceSwarmEnv, draw
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.maps import dataset
from swarm_ppo.planning.flow import NEIGHBOURS as FLOW_NEIGHBOURS
from tests.conftest import make_mapset

DATA = {"size": [8, 8, 8], "max_obstacles": 12, "max_obstacle_size": 4}


def blob_maps(num_maps: int, seed: int, env: EnvConfig) -> dataset.MapSet:
    from swarm_ppo.core.config import DataConfig

    return dataset.generate(DataConfig(**DATA, num_maps=num_maps), env, seed=seed, num_maps=num_maps)


def test_the_hash_is_the_python_restatement():
    """core.draws.key over tensors equals env/reference.draw over Python ints, and the reference's neighbour order
    is the flow module's."""
    rng = np.random.default_rng(0)
    counters = [torch.from_numpy(rng.integers(0, 2**40, size=50)) for _ in range(4)]
    ours = key(12345, *counters).tolist()
    assert [k & ((1 << 64) - 1) for k in ours] == [draw(12345, *(int(c[i]) for c in counters)) for i in range(50)]
    u = uniform(key(7, torch.arange(1000)))
    assert bool((u >= 0).all() and (u < 1).all()) and abs(float(u.mean()) - 0.5) < 0.05
    assert FLOW_NEIGHBOURS.tolist() == [list(n) for n in NEIGHBOURS]


def run_side_by_side(cfg: EnvConfig, maps: dataset.MapSet, num_envs: int, steps: int, seed: int) -> dict:
    """Step the batched env with random actions and one reference per env (rebuilt at each episode's start, with
    the env's own flow tables); count every mismatch of positions, delivery, reward terms, the applied action and
    the drift counts. Returns the counts and how many env steps drifted."""
    env = SwarmEnv(cfg, maps, num_envs, seed=seed)
    env.reset()
    moves = MOVES[cfg.moves]
    flow = env.perturbations.flow if env.perturbations is not None else False
    weights = (cfg.reward_target, cfg.reward_path, cfg.reward_collision, cfg.reward_distance)

    def reference(b: int) -> ReferenceSwarmEnv:
        m = int(env.map_index[b])
        episode = int(env.episode_id[b])
        # env.drift_randomise: the episode's factors, restated on Python ints (one draw per kind and episode)
        slip, carry, kick = ((draw(seed, stream, episode) >> 11) * 2.0**-53 if cfg.drift_randomise else 1.0
                             for stream in (perturbations.SLIP_LEVEL, perturbations.FLOW_LEVEL,
                                            perturbations.KICK_LEVEL))
        drift = Drift(seed=seed, episode=episode, actuation_error=cfg.actuation_error * slip,
                      brownian=cfg.brownian * kick,
                      carry_direction=env.perturbations.carry_direction[m].numpy() if flow else None,
                      carry_probability=carry * env.perturbations.carry_probability[m].numpy().astype(np.float64)
                      if flow else None)
        ref = ReferenceSwarmEnv(maps.obstacles[m], maps.paths[m, : maps.path_lengths[m]], moves, env.max_steps,
                                cfg.obstacles, weights, cfg.delivered_reward, drift=drift)
        ref.reset(env.positions[b].numpy())
        return ref

    refs = [reference(b) for b in range(num_envs)]
    generator = torch.Generator().manual_seed(seed)
    counts = {"mismatches": 0, "steps": 0, "drifted_steps": 0, "moves": 0, "refused": 0, "slips": 0}
    for _ in range(steps):
        actions = torch.randint(0, len(moves), (num_envs,), generator=generator)
        _, reward, terminated, truncated, info = env.step(actions)
        done = set(info.done_index.tolist())
        final = {int(b): i for i, b in enumerate(info.done_index.tolist())}
        for b, ref in enumerate(refs):
            _, ref_reward, ref_term, ref_trunc, terms = ref.step(int(actions[b]))
            positions = info.final_positions[final[b]] if b in done else env.positions[b]
            same = (positions.tolist() == [list(p) for p in ref.positions]
                    and math.isclose(float(reward[b]), ref_reward, rel_tol=1e-5, abs_tol=1e-3)
                    and [bool(terminated[b]), bool(truncated[b])] == [ref_term, ref_trunc]
                    and int(info.applied[b]) == ref.applied
                    and [int(info.drift_moves[b]), int(info.drift_refused[b])] == [ref.drift_moves, ref.drift_refused]
                    and [float(info.collisions[b]), float(info.target[b])] == [terms[2], terms[0]])
            counts["mismatches"] += not same
            counts["drifted_steps"] += bool(ref.drift_moves or ref.drift_refused or ref.applied != int(actions[b]))
            counts["moves"] += ref.drift_moves
            counts["refused"] += ref.drift_refused
            counts["slips"] += ref.applied != int(actions[b])
        counts["steps"] += num_envs
        refs = [reference(b) if b in done else ref for b, ref in enumerate(refs)]
    return counts


@pytest.mark.parametrize("mode", ["pass", "block"])
@pytest.mark.parametrize("drift", [{"brownian": 0.3}, {"actuation_error": 0.3}, {"flow_strength": 1.0},
                                   {"flow_strength": 0.5, "flow_inlet": "target", "brownian": 0.1,
                                    "actuation_error": 0.1}])
def test_the_batched_drift_is_the_reference_step_for_step(mode, drift):
    """Every perturbation alone and all together, both obstacle modes, the paper's reward: 0 mismatches."""
    cfg = EnvConfig(num_particles=4, start_box=2, max_steps=30, obstacles=mode, **drift)
    counts = run_side_by_side(cfg, blob_maps(16, 3, cfg), num_envs=16, steps=150, seed=11)
    assert counts["mismatches"] == 0, counts
    assert counts["drifted_steps"] > 0.2 * counts["steps"], counts  # the drift really acted
    if "brownian" in drift or "flow_strength" in drift:
        assert counts["moves"] > 0 and counts["refused"] > 0, counts  # walls and borders refused some
    if "actuation_error" in drift:
        assert counts["slips"] > 0, counts


def test_randomised_intensities_are_the_reference_with_each_episodes_own_levels():
    """env.drift_randomise: every episode's Brownian, slip and flow levels are its own draws, and the batched env
    is the reference run at those levels, step for step, both modes."""
    for mode in ("pass", "block"):
        cfg = EnvConfig(num_particles=4, start_box=2, max_steps=20, obstacles=mode, flow_strength=1.0,
                        brownian=0.4, actuation_error=0.4, drift_randomise=True)
        counts = run_side_by_side(cfg, blob_maps(16, 4, cfg), num_envs=16, steps=120, seed=5)
        assert counts["mismatches"] == 0 and counts["slips"] > 0 and counts["moves"] > 0, counts


def test_randomised_levels_spread_over_the_range_and_differ_per_episode():
    """The per-episode factors are uniform on [0, 1) (mean and spread of 4,000 episodes), independent across kinds,
    and a kind's drift rate follows its episode's factor: the kick rate of low-factor episodes is below the high."""
    cfg = EnvConfig(brownian=0.5, drift_randomise=True)
    drift = perturbations.Perturbations(cfg, torch.zeros(1, 4, 4, 4, dtype=torch.bool), seed=3)
    episodes = torch.arange(4000)
    kick, slip = drift.level(perturbations.KICK_LEVEL, episodes), drift.level(perturbations.SLIP_LEVEL, episodes)
    assert abs(float(kick.mean()) - 0.5) < 0.02 and abs(float(kick.std()) - 12 ** -0.5) < 0.02
    assert float(kick.min()) >= 0 and float(kick.max()) < 1
    assert abs(float(torch.corrcoef(torch.stack([kick, slip]))[0, 1])) < 0.05
    positions = torch.ones(4000, 1, 3, dtype=torch.long)
    moved = torch.zeros(4000)
    for step in range(20):
        *_, made, refused = drift.drift(positions, torch.zeros(4000, 1, dtype=torch.bool),
                                        torch.zeros(4000, dtype=torch.long), episodes, torch.full((4000,), step),
                                        torch.full((4000, 3), 3))
        moved += made + refused
    low, high = kick < 0.2, kick > 0.8
    assert float(moved[low].mean()) / 20 < 0.1 * 1.1 and float(moved[high].mean()) / 20 > 0.4 * 0.9


def test_a_hundred_thousand_drifted_steps_match_the_reference():
    """The issue's target: 0 mismatches over >= 100k perturbed env steps, every kind at once, both modes, with the
    navigation recipe's reward (once, potential shaping off: the reference has no potential)."""
    total = {"mismatches": 0, "drifted_steps": 0}
    for mode in ("pass", "block"):
        cfg = EnvConfig(num_particles=5, start_box=2, max_steps=40, obstacles=mode, delivered_reward="once",
                        flow_strength=0.75, brownian=0.15, actuation_error=0.15)
        counts = run_side_by_side(cfg, blob_maps(64, 5, cfg), num_envs=64, steps=1000, seed=2)
        total = {k: total[k] + counts[k] for k in total}
    assert total["mismatches"] == 0 and total["drifted_steps"] >= 100_000, total


def open_map_env(**drift) -> SwarmEnv:
    grid = np.zeros((1, 5, 5, 5), dtype=bool)
    grid[0, 2, 2, 2] = grid[0, 3, 1, 2] = True  # two wall voxels in the middle
    cfg = EnvConfig(num_particles=3, start_box=1, max_steps=50, **drift)
    return SwarmEnv(cfg, make_mapset(grid, [[(0, 0, 0)]], [[(0, 0, 0), (1, 1, 1), (0, 1, 0)]]), num_envs=1, seed=0)


def test_brownian_always_on_kicks_every_undelivered_particle_once_and_walls_refuse():
    """brownian=1: after the control move each undelivered particle takes exactly one of the 26 neighbour steps,
    or stays where the step would leave the map or enter a wall, and StepInfo counts both."""
    env = open_map_env(brownian=1.0)
    env.reset()
    generator = torch.Generator().manual_seed(1)
    refused_seen = 0
    for _ in range(300):
        action = torch.randint(0, env.num_actions, (1,), generator=generator)
        moved, _ = env.successors(env.positions, env.map_index, env.moves[action][:, None])
        after_move = torch.where(env.delivered[..., None], env.positions, moved)  # (1, P, 3)
        kicked = ~(env.delivered | after_move.eq(env.target[:, None]).all(-1))  # undelivered after the move
        _, _, _, _, info = env.step(action)
        positions = info.final_positions if len(info.done_index) else env.positions
        shift = positions - after_move
        went = shift.abs().sum(-1) > 0
        assert not (went & ~kicked).any()  # nobody else drifts
        assert all(tuple(s) in NEIGHBOURS for s in shift[went].tolist())
        # a kick never lands in a wall (the control move may, in pass mode: then a refused kick leaves it there)
        assert not (env.obstacles[0][tuple(positions[0].T)] & went[0]).any()
        assert int(info.drift_moves[0]) == int(went.sum())
        assert int(info.drift_refused[0]) == int((kicked & ~went).sum())
        refused_seen += int(info.drift_refused[0])
    assert refused_seen > 0


def test_a_refused_drift_is_not_a_collision_and_delivered_particles_stay():
    """A particle in a corner kicked every step: the steps off the map are refused, counted in drift_refused and
    never as collisions c(s); a particle on the target never moves again."""
    grid = np.zeros((1, 3, 3, 3), dtype=bool)
    cfg = EnvConfig(num_particles=2, start_box=2, max_steps=500, brownian=1.0)
    env = SwarmEnv(cfg, make_mapset(grid, [[(0, 0, 0)]], [[(0, 0, 0), (2, 2, 2)]]), num_envs=1, seed=0)
    env.reset()
    env.positions[0] = torch.tensor([[0, 0, 0], [2, 2, 2]])
    env.delivered[0] = torch.tensor([False, True])
    refused = collisions = 0
    back = int(np.flatnonzero((MOVES["paper12"] == [-1, 0, 0]).all(1))[0])
    for _ in range(40):
        _, _, _, _, info = env.step(torch.tensor([back]))
        refused += int(info.drift_refused[0])
        collisions += int(info.collisions[0])
        if len(info.done_index):
            break
        assert env.positions[0, 1].tolist() == [2, 2, 2] and bool(env.delivered[0, 1])
    assert refused > 0 and collisions == 0


def test_actuation_error_slips_at_its_rate_to_every_other_action_uniformly():
    env = open_map_env(actuation_error=0.25)
    env.reset()
    slips, others = 0, np.zeros(env.num_actions)
    n = 4000
    for _ in range(n):
        _, _, _, _, info = env.step(torch.tensor([0]))
        if bool(info.slipped[0]):
            slips += 1
            others[int(info.applied[0])] += 1
        else:
            assert int(info.applied[0]) == 0
    assert others[0] == 0
    assert abs(slips / n - 0.25) < 4 * math.sqrt(0.25 * 0.75 / n)
    expected = slips / (env.num_actions - 1)
    chi2 = float(((others[1:] - expected) ** 2 / expected).sum())
    assert chi2 < 35  # 11 degrees of freedom: p < 0.001 beyond 31.3


def test_flow_carries_along_a_tube_and_never_through_its_wall():
    """A straight tube along x at y = z = 1 in solid, from the inlet face x = 0 to the outlet face x = 5: -grad p
    points +x, every tube voxel's speed is the highest on the map, so with strength 1 a particle in the tube is
    carried +x every step (block mode: the control move into the tube's wall is refused) to the outlet face; it
    never leaves the tube."""
    grid = np.ones((1, 6, 3, 3), dtype=bool)
    grid[0, :, 1, 1] = False  # the tube
    grid[0, 0, :2, :2] = False  # the start corner (0,0,0) joined to it on the inlet face
    grid[0, 5, 1:, 1:] = False  # the target corner t = (5,2,2) joined to it on the outlet face
    cfg = EnvConfig(num_particles=1, start_box=0, max_steps=20, obstacles="block", flow_strength=1.0)
    env = SwarmEnv(cfg, make_mapset(grid, [[(0, 0, 0)]], [[(0, 0, 0)]]), num_envs=1, seed=0)
    env.reset()
    assert env.perturbations.velocity[0, 1:5, 1, 1, 0].gt(0).all()  # -grad p points +x along the tube
    env.positions[0, 0] = torch.tensor([1, 1, 1])
    into_wall = int(np.flatnonzero((MOVES["paper12"] == [0, 1, 0]).all(1))[0])  # (1,2,1) is a wall: refused
    xs = []
    for _ in range(4):
        _, _, _, _, info = env.step(torch.tensor([into_wall]))
        assert int(info.collisions[0]) == 1  # the refused control move is a collision; the drift never is
        xs.append(int(env.positions[0, 0, 0]))
        assert env.positions[0, 0, 1:].tolist() == [1, 1]  # along the tube, never into its wall
    assert xs == [2, 3, 4, 5]


def test_drift_off_never_builds_perturbations_and_reports_nothing():
    env = open_map_env()
    assert env.perturbations is None
    env.reset()
    _, _, _, _, info = env.step(torch.tensor([3]))
    assert int(info.applied[0]) == 3 and not bool(info.slipped[0]) and float(info.drift_moves[0]) == 0


@pytest.mark.parametrize("key_value, needle", [("brownian=-0.1", "env.brownian=-0.1 must be a probability"),
                                               ("actuation_error=1.5", "env.actuation_error=1.5 must be"),
                                               ("flow_strength=-1", "env.flow_strength=-1.0 must be >= 0"),
                                               ("flow_strength=nan", "env.flow_strength=nan must be a finite number"),
                                               ("flow_inlet=side", "env.flow_inlet='side' is not allowed")])
def test_bad_drift_values_are_one_line_errors(key_value, needle):
    name, value = key_value.split("=")
    cfg = EnvConfig(**{name: value if name == "flow_inlet" else float(value)})
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(")):
        validate_env(cfg, [8, 8, 8])


def test_the_drift_streams_are_distinct():
    assert len({perturbations.SLIP, perturbations.SLIP_ACTION, perturbations.CARRY, perturbations.KICK,
                perturbations.KICK_DIRECTION}) == 5


def test_ego_flow_channels_show_each_voxels_expected_carry_and_the_network_reads_them():
    """env.ego_flow: channels 5-7 of each view hold the carry probability times the offset it carries to, at every
    voxel of the view (0 outside the map), checked voxel by voxel against the env's flow tables; the ego network
    convolves them (changing only them changes its logits), and a policy trained without them refuses a run with
    them."""
    from swarm_ppo.core.config import ModelConfig
    from swarm_ppo.learn import model

    cfg = EnvConfig(num_particles=3, start_box=2, max_steps=30, obs="ego", ego_radius=2, flow_strength=0.8,
                    brownian=0.05, ego_flow=True)
    maps = blob_maps(4, 9, cfg)
    env = SwarmEnv(cfg, maps, num_envs=4, seed=0)
    views = env.reset()
    assert views.shape == (4, 3, 8, 5, 5, 5)
    expected = (env.perturbations.carry_probability[..., None]
                * FLOW_NEIGHBOURS[env.perturbations.carry_direction.clamp(min=0)].float())  # (N, V, 3)
    size = torch.tensor(env.size)
    for b in range(4):
        for p in range(3):
            centre = env.positions[b, p]
            for offset in [(-2, 0, 1), (0, 0, 0), (1, -1, 2), (2, 2, 2), (-1, 1, 0)]:
                q = centre + torch.tensor(offset)
                seen = views[b, p, 5:, offset[0] + 2, offset[1] + 2, offset[2] + 2]
                if ((q >= 0) & (q < size)).all():
                    flat = int((q * env.strides).sum())
                    torch.testing.assert_close(seen, expected[int(env.map_index[b]), flat])
                else:
                    assert seen.eq(0).all()
    assert views[:, :, 5:].abs().sum() > 0
    net = model.build(ModelConfig(conv_channels=[8, 8], feature_dim=16, head_dim=16), cfg, tuple(env.size), 12)
    logits, _ = net(views)
    changed = views.clone()
    changed[:, :, 5:] = torch.rand_like(changed[:, :, 5:])
    assert not torch.allclose(net(changed)[0], logits)
    with pytest.raises(ConfigError, match="env.ego_flow=true needs env.obs=ego"):
        validate_env(EnvConfig(ego_flow=True), [8, 8, 8])


def test_a_policy_without_the_flow_channels_refuses_a_run_with_them(tmp_path):
    import dataclasses

    from swarm_ppo.core.config import ModelConfig, validate
    from swarm_ppo.learn import checkpoint, model
    from tests.test_train import compose_config

    config = dataclasses.asdict(validate(compose_config("experiment=nav1")))
    checkpoint.save_policy(config, model.build(ModelConfig(**config["model"]), EnvConfig(**config["env"]),
                                               (10, 10, 10), 12).state_dict(), None, tmp_path / "plain.pt")
    with_flow = dataclasses.asdict(validate(compose_config("experiment=nav1", "env.ego_flow=true",
                                                           "env.flow_strength=0.5")))
    with pytest.raises(checkpoint.CheckpointError, match=r"env.ego_flow: checkpoint False vs run True"):
        checkpoint.load_policy(tmp_path / "plain.pt", with_flow)
    checkpoint.load_policy(tmp_path / "plain.pt", dataclasses.asdict(validate(compose_config(
        "experiment=nav1", "env.flow_strength=0.5", "env.brownian=0.1"))))  # drift alone needs no other network


def test_the_gymnasium_adapter_drifts():
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    import swarm_ppo.gym  # noqa: F401  (registers SwarmNav-v0)

    env = gymnasium.make("SwarmNav-v0", num_maps=6, obs="ego", reward_potential=1.0, reward_distance=0.0,
                         flow_strength=0.5, brownian=0.1, actuation_error=0.1, ego_flow=True)
    check_env(env.unwrapped, skip_render_check=True)  # seeded resets repeat, every channel within its bounds
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2, 8, 5, 5, 5) and env.observation_space.contains(obs)


def test_the_replanning_oracle_without_drift_plays_an_optimal_plan():
    """Without drift the state after an optimal plan's first move has an optimal plan of one step less (Bellman), so
    the oracle replanning every step reaches every episode's end with the collisions and steps of the plan computed
    once: the two controllers agree episode by episode (both searches finish on these maps)."""
    from swarm_ppo.control.baselines import OracleController, ReplanningOracleController
    from swarm_ppo.evaluation.evaluate import run_episodes

    cfg = EnvConfig(num_particles=3, start_box=2, max_steps=30, starts="dataset")
    maps = blob_maps(12, 4, cfg)
    once = run_episodes(SwarmEnv(cfg, maps, 12), OracleController(budget=200_000), 12)
    mpc_controller = ReplanningOracleController(budget=200_000)
    mpc = run_episodes(SwarmEnv(cfg, maps, 12), mpc_controller, 12)
    assert once["reached_all"].all() and (mpc["reached_all"] == once["reached_all"]).all()
    assert (mpc["collisions"] == once["collisions"]).all() and (mpc["steps"] == once["steps"]).all()
    assert len(mpc_controller.decision_seconds) == int(once["steps"].max())


def test_an_episode_under_flow_carries_its_field_and_is_drawn(tmp_path):
    """plot: an episode recorded with env.flow_strength keeps its map's expected carry per voxel (the env's own
    flow tables), and its figure draws the arrows; without flow it keeps none."""
    from swarm_ppo.control.baselines import make_baseline
    from swarm_ppo.figures import plot

    cfg = EnvConfig(num_particles=2, start_box=2, max_steps=30, flow_strength=0.5, flow_inlet="target")
    maps = blob_maps(2, 6, cfg)
    episode = plot.rollout_trajectory(maps, make_baseline("corner"), 1, cfg)
    env = SwarmEnv(cfg, maps.subset(slice(1, 2)), 1)
    assert np.array_equal(episode.flow, env.perturbations.expected_carry()[0].view(*env.size, 3).numpy())
    assert plot.plot_episode(episode, tmp_path / "flow.png").stat().st_size > 10_000
    plain = plot.rollout_trajectory(maps, make_baseline("corner"), 1, EnvConfig(num_particles=2, max_steps=30))
    assert plain.flow is None
