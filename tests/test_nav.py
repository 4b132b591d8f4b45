"""The navigation recipe (experiments/nav.md): the cost-to-go field against an independent shortest-path
solver, the ego views and the shaping term against hand-computed values and the telescoping property, the
ego network's invariances, and the learning regression test: a short nav1 run must read the map."""

import copy
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from swarm_ppo.core.config import ConfigError, EnvConfig, ModelConfig, validate
from swarm_ppo.core.moves import MOVES
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.evaluation.evaluate import evaluate
from swarm_ppo.learn import checkpoint, model
from swarm_ppo.learn.train import train
from swarm_ppo.planning import oracle
from swarm_ppo.planning.cost_to_go import cost_to_go
from tests.conftest import make_mapset
from tests.learning import nav1_outcome
from tests.test_train import compose_config


def reference_cost_to_go(obstacles: np.ndarray, moves: np.ndarray, mode: str, w: float,
                         target: int | None = None) -> np.ndarray:
    """scipy's Dijkstra from the target (flat index; None: t) on the reversed single-particle graph of
    `oracle.transitions` (the host copy of the movement rule), each edge costing 1 + w * collision, parallel
    edges reduced to their cheapest."""
    nxt, hit = oracle.transitions(obstacles, moves, mode, target)
    voxels = len(nxt)
    cost = np.full((voxels, voxels), np.inf)
    src = np.repeat(np.arange(voxels), nxt.shape[1])
    np.minimum.at(cost, (src, nxt.reshape(-1)), 1.0 + w * hit.reshape(-1))
    np.fill_diagonal(cost, np.inf)  # staying put never shortens a path
    rows, cols = np.nonzero(np.isfinite(cost))
    graph = csr_matrix((cost[rows, cols], (cols, rows)), shape=(voxels, voxels))  # reversed: t -> v
    return dijkstra(graph, indices=voxels - 1 if target is None else target)


@pytest.mark.parametrize("mode", ["pass", "block"])
@pytest.mark.parametrize("moves", ["paper12", "face6", "moore26"])
def test_cost_to_go_matches_dijkstra_on_random_maps(mode, moves):
    rng = np.random.default_rng(7)
    grids = rng.random((6, 5, 4, 6)) < 0.3
    grids[:, 0, 0, 0] = grids[:, -1, -1, -1] = False
    grids[0] = False  # an empty map
    ours = cost_to_go(torch.from_numpy(grids), torch.from_numpy(MOVES[moves]), mode, 7.0, maps_per_chunk=4).numpy()
    for g in range(len(grids)):
        ref = reference_cost_to_go(grids[g], MOVES[moves], mode, 7.0)
        finite = np.isfinite(ref)
        np.testing.assert_allclose(ours[g][finite], ref[finite])
        if (~finite).any():  # walled-in voxels (block mode): worse than every reachable voxel, still finite
            assert np.all(ours[g][~finite] > ref[finite].max())


def test_env_cost_at_reads_the_field_of_the_map_it_is_given():
    """SwarmEnv.cost_at on one env with four maps: by default the map the env is on, with `map_index` any other
    one (how a probe prices the last state of an episode after the auto-reset moved on), each against scipy."""
    rng = np.random.default_rng(3)
    grids = rng.random((4, 5, 5, 5)) < 0.25
    grids[:, 0, 0, 0] = grids[:, -1, -1, -1] = False
    grids[:, :2, :2, :2] = False  # room for the start set
    starts = np.zeros((4, 1, 3), dtype=np.int16)
    env = SwarmEnv(EnvConfig(num_particles=1, obs="ego", reward_potential=1.0), make_mapset(
        grids, [[(0, 0, 0)]] * 4, starts), num_envs=1, seed=0)
    env.reset()
    voxels = torch.from_numpy(np.argwhere(~grids[0]).astype(np.int64))[None]  # (1, V, 3): free voxels of map 0
    flat = (voxels[0] * torch.tensor([25, 5, 1])).sum(1).numpy()
    for k in range(4):
        want = reference_cost_to_go(grids[k], MOVES["paper12"], "pass", EnvConfig().potential_collision_cost)
        np.testing.assert_allclose(env.cost_at(voxels, torch.tensor([k]))[0].numpy(), want[flat])
    current = int(env.map_index[0])
    torch.testing.assert_close(env.cost_at(voxels), env.cost_at(voxels, torch.tensor([current])))


def test_cost_to_go_hand_computed():
    grid = np.zeros((1, 3, 3, 3), dtype=bool)
    moves = torch.from_numpy(MOVES["paper12"])
    empty = cost_to_go(torch.from_numpy(grid), moves, "pass", 10.0)[0].view(3, 3, 3)
    # each planar diagonal adds 2 to x+y+z, which must grow from 0 to 6: three moves; one face move from a
    # face neighbour of t; (2,2,1) -> t is one face move
    assert empty[0, 0, 0] == 3 and empty[2, 2, 1] == 1 and empty[2, 2, 2] == 0 and empty[1, 1, 2] == 1
    # an obstacle on (2,2,1), t's face neighbour along z: every move from (2,2,0) that raises z lands on it
    # (clamping), and no 2-move path around it exists with same-sign diagonals, so the detour costs 3
    grid[0, 2, 2, 1] = True
    blocked = cost_to_go(torch.from_numpy(grid), moves, "pass", 10.0)[0].view(3, 3, 3)
    assert blocked[2, 2, 0] == 3  # e.g. (0,-1,-1) -> (2,1,0), +z -> (2,1,1), (0,1,1) -> t
    assert blocked[2, 2, 1] == 1  # leaving an obstacle costs nothing extra; entering it does
    assert cost_to_go(torch.from_numpy(grid), moves, "pass", 0.5)[0].view(3, 3, 3)[2, 2, 0] == 2.5  # cheap hit


def ego_env(grid, starts, **env):
    maps = make_mapset(grid, [[(0, 0, 0)]] * len(grid), starts)
    cfg = EnvConfig(num_particles=len(starts[0]), obs="ego", ego_radius=1, starts="dataset", **env)
    return SwarmEnv(cfg, maps, len(grid))


def test_ego_view_hand_computed():
    grid = np.zeros((1, 4, 4, 4), dtype=bool)
    grid[0, 1, 0, 0] = True  # right next to the particle at the origin, along +x
    env = ego_env(grid, [[(0, 0, 0), (3, 3, 3)]])
    views = env.reset()
    assert views.shape == (1, 2, 5, 3, 3, 3)
    origin = views[0, 0]  # view index (i, j, k) is the offset (i-1, j-1, k-1)
    assert origin[0, 2, 1, 1] == 1 and origin[0].sum() == 1  # the one obstacle, at offset (+1, 0, 0)
    assert origin[1, 0].all() and origin[1, :, 0].all() and origin[1, 2, 2, 2] == 0  # -x and -y lie outside
    field = cost_to_go(torch.from_numpy(grid), env.moves, "pass", 10.0)[0].view(4, 4, 4)
    assert origin[2, 2, 2, 1] == (field[1, 1, 0] - field[0, 0, 0]).clamp(-3, 3)
    assert origin[2, 0].eq(0).all()  # no cost-to-go step outside the map
    assert origin[3].eq(1).all() and torch.allclose(origin[4], field[0, 0, 0] / env.max_steps)
    assert views[0, 1, 3].eq(0).all()  # the particle on t is delivered
    blind = ego_env(grid, [[(0, 0, 0), (3, 3, 3)]], ego_field=False).reset()  # env.ego_field=false: map only
    assert blind[:, :, [2, 4]].eq(0).all() and torch.equal(blind[:, :, [0, 1, 3]], views[:, :, [0, 1, 3]])


def test_a_checkpoint_of_a_removed_lever_is_refused_with_the_commit_that_runs_it(tmp_path):
    """env.potential, env.ego_position and env.ego_swarm left the code (docs/paper.md): a checkpoint that stores them
    at their "off" value loads as before; one trained with a lever on is refused in one line naming the commit."""
    config = dataclasses.asdict(validate(compose_config("experiment=nav1")))
    weights = model.build(ModelConfig(**config["model"]), EnvConfig(**config["env"]), (10, 10, 10), 12).state_dict()
    old = copy.deepcopy(config)
    old["env"].update(potential="sum", ego_position=False, ego_swarm=False)  # as every shipped model stores them
    checkpoint.save_policy(old, weights, None, tmp_path / "old.pt")
    checkpoint.load_policy(tmp_path / "old.pt", config)
    for key, value in (("potential", "compaction"), ("ego_swarm", True)):
        used = copy.deepcopy(old)
        used["env"][key] = value
        checkpoint.save_policy(used, weights, None, tmp_path / f"{key}.pt")
        with pytest.raises(checkpoint.CheckpointError, match=rf"trained with env\.{key}={value}, a lever removed .*"
                                                             rf"git checkout {checkpoint.REMOVED_AT}"):
            checkpoint.load_policy(tmp_path / f"{key}.pt", config)


def test_shaping_telescopes_to_the_potential_difference():
    """sum_t gamma^t F_t = gamma^T Phi(s_T) - Phi(s_0) along any trajectory (Ng et al. 1999)."""
    rng = np.random.default_rng(3)
    size = (6, 6, 6)
    grid = rng.random((1, *size)) < 0.25
    grid[0, 0, 0, 0] = grid[0, -1, -1, -1] = False
    starts = [[(0, 0, 0), (0, 1, 0), (1, 0, 0)]]
    gamma = 0.9
    plain = ego_env(grid, starts, max_steps=500)
    shaped = ego_env(grid, starts, max_steps=500, reward_potential=1.0, potential_gamma=gamma)
    plain.reset(), shaped.reset()
    field = cost_to_go(torch.from_numpy(grid), plain.moves, "pass", 10.0)[0]

    def phi(env):
        return -field[(env.positions * env.strides).sum(-1)].sum().item()

    phi_start, total = phi(shaped), 0.0
    actions = rng.integers(0, 12, size=30)
    for t, action in enumerate(actions):
        a = torch.tensor([int(action)])
        _, r_shaped, terminated, _, _ = shaped.step(a)
        total += gamma**t * (r_shaped.item() - plain.step(a)[1].item())
        if terminated.item():  # every particle on t: Phi = 0 (the env has already reset)
            horizon, phi_end = t + 1, 0.0
            break
    else:
        horizon, phi_end = len(actions), phi(shaped)
    assert horizon > 1
    assert math.isclose(total, gamma**horizon * phi_end - phi_start, rel_tol=1e-5, abs_tol=1e-4)


def test_ego_network_ignores_particle_order_and_delivered_particles():
    torch.manual_seed(0)
    net = model.build(ModelConfig(conv_channels=[8, 8], feature_dim=16, head_dim=16, value_head="linear"),
                      EnvConfig(obs="ego", ego_radius=2), (10, 10, 10), 12)
    views = torch.rand(4, 6, 5, 5, 5, 5)
    views[:, :, 3] = (torch.rand(4, 6, 1, 1, 1) < 0.7).float()  # the active channel
    assert (views[:, :, 3, 0, 0, 0] < 0.5).any()
    views[:, 0, 3] = 1.0
    logits, values = net(views)
    perm = torch.randperm(6)
    logits_p, values_p = net(views[:, perm])
    torch.testing.assert_close(logits_p, logits)
    torch.testing.assert_close(values_p, values)
    # what a delivered particle's view shows does not matter
    changed = views.clone()
    inactive = changed[:, :, 3, 2, 2, 2] < 0.5  # (B, P)
    changed[inactive, :3] = torch.rand_like(changed[inactive, :3])
    torch.testing.assert_close(net(changed)[0], logits)


@pytest.mark.parametrize("override, needle", [
    ("env.reward_potential=1 env.potential_gamma=0.9", "must equal ppo.gamma"),
    ("env.reward_potential=nan", "env.reward_potential"),
    ("env.potential_collision_cost=-1", "env.potential_collision_cost"),
    ("env.ego_radius=0", "env.ego_radius"),
    ("env.obs=ego env.ego_radius=1 model.kernel_size=3", "model.kernel_size"),
])
def test_recipe_keys_are_validated(override, needle):
    with pytest.raises(ConfigError, match=needle):
        validate(compose_config("experiment=nav1", *override.split()))


def test_paper_experiments_keep_the_paper_reward_and_observation():
    for name in ("exp1", "exp2", "exp3_p10_10", "exp5_10"):
        env = validate(compose_config(f"experiment={name}")).env
        assert env.reward_potential == 0.0 and env.obs == "paper"


def test_shipped_nav_mixed_policy_delivers_on_mixed_maps(tmp_path):
    """experiments/models/nav_mixed.pt (nav_mixed under ppo.shield on the free-path field, seed 1;
    experiments/nav_scale.md) under eval.shield with the field it was trained on, on 60 held-out mixed 20^3 maps
    (blobs, buildings, vessels) with 10 particles, env seed 1. Measured (docs/reliability.md, `python
    experiments/learning_margins.py nav_mixed_model`): over seeds 0-4 and seed 0 with oneDNN off, one thread and
    bf16, every swarm delivered on 0.933-0.950 of the maps sampled and 0.800 greedy, collision-free on 1.000 each
    time. The bounds leave 0.10 / 0.10 / 0.05 of room; the buildings are most of what it misses."""
    from tests.learning import nav_mixed_model_outcome

    outcome = nav_mixed_model_outcome(tmp_path, "seed=1")
    assert outcome["reached"] >= 0.83 and outcome["reached_greedy"] >= 0.70, outcome
    assert outcome["free_learned"] >= 0.95, outcome


def test_shipped_nav_mixed_policy_under_every_rule(tmp_path):
    """The same model and maps as above, also under eval.stack_descend (a stacked swarm descends the field) and
    eval.avoid_revisits (docs/baselines.md). Measured (docs/reliability.md, `python experiments/learning_margins.py
    nav_mixed_hybrid_model`): over seeds 0-4 and seed 0 with oneDNN off, one thread and bf16, every swarm delivered on
    0.967-0.983 of the maps sampled and 0.983 greedy, collision-free on 1.000. The greedy bound, 0.88, is above the
    0.800 the network reaches greedy without the two rules (the test above), so a rule that stopped acting fails it."""
    from tests.learning import nav_mixed_hybrid_model_outcome

    outcome = nav_mixed_hybrid_model_outcome(tmp_path, "seed=1")
    assert outcome["reached"] >= 0.88 and outcome["reached_greedy"] >= 0.88, outcome
    assert outcome["free_learned"] >= 0.95, outcome


def test_shipped_nav_scale_policy_under_its_rules(tmp_path):
    """experiments/models/nav_scale.pt (experiment=nav_scale, seed 1: nav_mixed trained under the shield with the
    hand-off, 60,000 episodes) on the same maps as the two tests above, under its experiment's rules. Measured
    (docs/reliability.md, `python experiments/learning_margins.py nav_scale_model`): over seeds 0-4 and seed 0 with
    oneDNN off, one thread and bf16, every swarm delivered on 0.967-0.983 of the maps sampled and 0.983 greedy,
    collision-free on 1.000. Without eval.stack_descend the network delivers nothing (it never moved a stack), so
    the 0.88 fails if the hand-off stops acting."""
    from tests.learning import nav_scale_model_outcome

    outcome = nav_scale_model_outcome(tmp_path, "seed=1")
    assert outcome["reached"] >= 0.88 and outcome["reached_greedy"] >= 0.88, outcome
    assert outcome["free_learned"] >= 0.95, outcome


def test_nav_scale_experiment_trains_the_shipped_nav_scale_policy():
    """`experiment=nav_scale seed=1` is the config nav_scale.pt was trained with: as a resume of it, it differs in no
    key training reads; nav_mixed's own config (another cost-to-go field, no shield, no hand-off) is refused."""
    from tests.learning import NAV_SCALE_MODEL

    state = checkpoint.load(NAV_SCALE_MODEL)
    ours = dataclasses.asdict(validate(compose_config("experiment=nav_scale", "seed=1")))
    assert checkpoint.resume_config(state, ours, NAV_SCALE_MODEL)["ppo"]["stack_descend"]
    nav_mixed = dataclasses.asdict(validate(compose_config("experiment=nav_mixed", "seed=1")))
    with pytest.raises(checkpoint.CheckpointError, match="potential_collision_cost.*ppo.shield.*ppo.stack_descend"):
        checkpoint.resume_config(state, nav_mixed, NAV_SCALE_MODEL)


def test_short_nav1_run_reads_the_map(tmp_path):
    """The learning regression test: nav1's full 30,000 episodes (fixed seed, about a minute on 2 cores), then
    the greedy policy on 300 held-out maps beside `corner` and its own action sequences replayed blind.

    A state-independent policy cannot pass: greedy, it repeats one action and never reaches t; sampled or
    open-loop, it does no better than its own action sequences replayed blind on other maps (0.78-0.84
    collision-free) or `corner` (0.84). The bounds come from runs over seeds and perturbed float rounding
    (docs/reliability.md, "Learning tests on other machines"): the worst run measured is 0.98 collision-free,
    so 0.95 leaves 0.03 of margin, and the policy beat both state-independent references by >= 0.14."""
    outcome = nav1_outcome(tmp_path)
    assert outcome["reached"] >= 0.98, outcome
    assert outcome["free_learned"] >= 0.95, outcome
    assert outcome["free_learned"] >= max(outcome["free_corner"], outcome["free_blind"]) + 0.08, outcome


def test_exported_policy_is_small_and_acts_like_its_checkpoint(tmp_path):
    from tests.test_train import SMOKE

    train(compose_config("experiment=nav1", *SMOKE, "logger.tensorboard=false"), tmp_path / "run")
    exported = checkpoint.export_policy(tmp_path / "run", tmp_path / "nav1.pt")
    config = dataclasses.asdict(validate(compose_config("experiment=nav1")))
    full = checkpoint.load_policy(tmp_path / "run", config)
    small = checkpoint.load_policy(exported, config)
    views = torch.rand(7, 2, 5, 5, 5, 5)
    torch.testing.assert_close(small(views), full(views), rtol=0, atol=0)
    assert exported.stat().st_size < (tmp_path / "run" / "checkpoints" / "latest.pt").stat().st_size / 2


def test_gymnasium_env_with_ego_views():
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    import swarm_ppo.gym  # noqa: F401  (registers SwarmNav-v0)

    kwargs = {"num_maps": 6, "obs": "ego", "reward_potential": 1.0, "reward_distance": 0.0}
    env = gymnasium.make("SwarmNav-v0", **kwargs)
    check_env(env.unwrapped, skip_render_check=True)  # rendering ego views is refused, tested below
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2, 5, 5, 5, 5) and env.observation_space.contains(obs)
    with pytest.raises(ValueError, match="ego"):
        gymnasium.make("SwarmNav-v0", render_mode="rgb_array", **kwargs)
    vector = gymnasium.make_vec("SwarmNav-v0", num_envs=3, **kwargs)
    assert vector.reset(seed=0)[0].shape == (3, 2, 5, 5, 5, 5)


SHIPPED_NAV1 = Path(__file__).resolve().parents[1] / "experiments" / "models" / "nav1.pt"


def _free_rate(tmp_path, *overrides) -> tuple[float, float]:
    config = compose_config("experiment=nav1", "eval.num_maps=40", "logger.progress=false",
                            f"eval.out={tmp_path}/eval.json", *overrides)
    summary = evaluate(config, tmp_path)["rows"][0]["summary"]
    return summary["reached_all_rate"]["mean"], summary["collision_free_rate"]["mean"]


@pytest.mark.parametrize("size", ["[16,16,16]", "[12,9,15]"])
def test_an_ego_policy_runs_on_maps_of_another_size(tmp_path, size):
    """The shipped nav1 model was trained on 10^3 maps only. Its network sees one 5^3 view per particle and pools
    over the particles, so it runs on any map (issue 21). Greedy on 100 held-out maps it delivered every swarm on
    16^3 and on 12x9x15, collision-free on 1.00 and 0.97 of them, where `corner` is on 0.91 and 0.83: reading
    the map carries over to sizes it never saw."""
    reached, free = _free_rate(tmp_path, f"data.size={size}", f"eval.checkpoint={SHIPPED_NAV1}", "eval.greedy=true")
    _, free_corner = _free_rate(tmp_path, f"data.size={size}", "eval.controller=corner")
    assert reached >= 0.95 and free >= 0.9 and free >= free_corner, (reached, free, free_corner)


def test_a_grid_policy_still_refuses_maps_of_another_size(tmp_path):
    from tests.test_train import SMOKE

    train(compose_config("experiment=exp1", *SMOKE, "logger.tensorboard=false"), tmp_path / "run")
    config = dataclasses.asdict(validate(compose_config("experiment=exp1", "data.size=[12,12,12]")))
    with pytest.raises(checkpoint.CheckpointError, match=r"data.size: checkpoint \[10, 10, 10\] vs run \[12, 12, 12\]"
                                                         r".*env.obs=ego networks run on any size"):
        checkpoint.load_policy(tmp_path / "run", config)
    ego = dataclasses.asdict(validate(compose_config("experiment=nav1", "data.size=[12,12,12]")))
    assert checkpoint.load_policy(SHIPPED_NAV1, ego).features is not None  # the same key passes for ego


def test_a_policy_trained_with_the_hand_off_warns_without_it(caplog):
    """nav_scale.pt never chose a stacked swarm's moves (ppo.stack_descend): loaded for a run without
    eval.stack_descend it is warned about, with it (its experiment's default) it loads silently."""
    from tests.learning import NAV_SCALE_MODEL

    without = dataclasses.asdict(validate(compose_config("experiment=nav_scale", "eval.stack_descend=false")))
    with caplog.at_level("WARNING", logger="swarm_ppo.learn.checkpoint"):
        checkpoint.load_policy(NAV_SCALE_MODEL, without)
    assert "trained with ppo.stack_descend" in caplog.text and "eval.stack_descend=true" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING", logger="swarm_ppo.learn.checkpoint"):
        checkpoint.load_policy(NAV_SCALE_MODEL, dataclasses.asdict(validate(compose_config("experiment=nav_scale"))))
    assert caplog.text == ""


def test_a_clone_of_a_hand_off_config_is_not_warned_about(caplog, tmp_path):
    """A policy fitted by `imitate` never ran PPO, so a config that says ppo.stack_descend (flow_vessels_track's,
    from nav_scale) did not shape it: loaded without eval.stack_descend it is not warned about; the same weights
    and config saved as a PPO export are."""
    from tests.learning import FLOW_TRACK_MODEL

    state = checkpoint.load(FLOW_TRACK_MODEL)
    assert state["imitated"] and state["config"]["ppo"]["stack_descend"]
    run = dataclasses.asdict(validate(compose_config("experiment=flow_vessels_track")))
    assert not run["eval"]["stack_descend"]
    with caplog.at_level("WARNING", logger="swarm_ppo.learn.checkpoint"):
        checkpoint.load_policy(FLOW_TRACK_MODEL, run)
    assert "trained with ppo.stack_descend" not in caplog.text
    assert checkpoint.load(checkpoint.export_policy(FLOW_TRACK_MODEL, tmp_path / "again.pt"))["imitated"]  # kept
    checkpoint.save_policy(state["config"], state["model"], state.get("data_fingerprint"), tmp_path / "ppo.pt")
    with caplog.at_level("WARNING", logger="swarm_ppo.learn.checkpoint"):
        checkpoint.load_policy(tmp_path / "ppo.pt", run)
    assert "trained with ppo.stack_descend" in caplog.text


def test_a_policy_shown_another_field_than_it_trained_on_is_warned_about(caplog):
    """nav1.pt learned from D priced at 10 per collision; the free-path field (100) runs, with a warning naming
    the key and both values, and the same price runs silently."""
    ego = dataclasses.asdict(validate(compose_config("experiment=nav1", "env.potential_collision_cost=100")))
    with caplog.at_level("WARNING", logger="swarm_ppo.learn.checkpoint"):
        checkpoint.load_policy(SHIPPED_NAV1, ego)
    assert "env.potential_collision_cost is 100.0 here but 10.0 in training" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING", logger="swarm_ppo.learn.checkpoint"):
        checkpoint.load_policy(SHIPPED_NAV1, dataclasses.asdict(validate(compose_config("experiment=nav1"))))
    assert "cost-to-go field" not in caplog.text
