"""Baseline controllers against hand-computed minima and traces, and delivery properties in the env."""

import copy

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components, dijkstra

from swarm_ppo.control.baselines import BASELINES, OracleController, RandomController, make_baseline
from swarm_ppo.control.policy import PolicyController
from swarm_ppo.control.shield import safe_actions
from swarm_ppo.core.config import CONTROLLERS, Config, ConfigError, DataConfig, EnvConfig, EvalConfig, validate
from swarm_ppo.core.moves import MOVES
from swarm_ppo.env.reference import ReferenceSwarmEnv, grid_graph
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.evaluation.factory import make_controller
from swarm_ppo.learn.model import ActorCritic
from swarm_ppo.maps.dataset import generate
from swarm_ppo.planning.gathering import corner_sequence
from tests.conftest import make_mapset

FACE6 = {"+x": 0, "-x": 1, "+y": 2, "-y": 3, "+z": 4, "-z": 5}


@pytest.mark.parametrize(("moves_name", "size", "length"), [
    ("paper12", (10, 10, 10), 14),  # each push covers <= 2 axes: ceil(3 * 9 / 2)
    ("edge18", (10, 10, 10), 14),  # the same positive planar diagonals
    ("face6", (10, 10, 10), 27),  # one axis per push: 9 + 9 + 9
    ("moore26", (10, 10, 10), 9),  # (1, 1, 1) nine times
    ("paper12", (4, 6, 10), 9),  # z needs 9 pushes; 3 x (1,0,1), 5 x (0,1,1), 1 x (0,0,1) cover x and y too
    ("face6", (4, 6, 10), 17),
    ("moore26", (4, 6, 10), 9),
])
def test_corner_sequence_has_the_hand_computed_minimum_length(moves_name, size, length):
    assert len(corner_sequence(MOVES[moves_name], size)) == length


def shortest_synchronizing_length(moves, size):
    """Fewest actions of any sequence, negative moves included, that clamps every voxel onto t: breadth-first
    search over images of the whole map (each image of a box under a clamped shift is a box)."""
    hi = np.array(size) - 1
    frontier = {(0, 0, 0, *hi)}  # boxes as (lo, hi) corners
    seen = set(frontier)
    for depth in range(1, 100):
        nxt = set()
        for box in frontier:
            lo, up = np.array(box[:3]), np.array(box[3:])
            for m in moves:
                image = (*np.clip(lo + m, 0, hi), *np.clip(up + m, 0, hi))
                if image == (*hi, *hi):
                    return depth
                if image not in seen:
                    seen.add(image)
                    nxt.add(image)
        frontier = nxt
    raise AssertionError("no synchronizing sequence")


@pytest.mark.parametrize("moves_name", list(MOVES))
@pytest.mark.parametrize("size", [(3, 3, 3), (2, 3, 5), (4, 2, 3)])
def test_corner_sequence_is_the_shortest_of_all_sequences(moves_name, size):
    assert len(corner_sequence(MOVES[moves_name], size)) == shortest_synchronizing_length(MOVES[moves_name], size)


@pytest.mark.parametrize("moves_name", list(MOVES))
def test_push_sequences_do_not_depend_on_what_was_asked_before(moves_name):
    """gathering keeps one table of fewest pushes per move set and grows it to the largest requirement asked; the
    sequence for a requirement must be the one computed with every cache emptied, whatever came before it."""
    from swarm_ppo.planning import gathering

    needs = [tuple(int(n) for n in need) for need in np.random.default_rng(0).integers(0, 7, (12, 3))]

    def fresh(need):
        gathering._FEWEST.clear()
        gathering._cover.cache_clear()
        return gathering.push_sequence(MOVES[moves_name], need).tolist()
    expected = [fresh(need) for need in needs]
    gathering._FEWEST.clear()
    gathering._cover.cache_clear()
    assert [gathering.push_sequence(MOVES[moves_name], need).tolist() for need in needs] == expected  # growing
    assert [gathering.push_sequence(MOVES[moves_name], need).tolist() for need in needs[::-1]] == expected[::-1]


def run(env, controller, max_steps):
    """Step from reset for up to `max_steps`: per env the step of its first termination (0: none) and the
    collisions up to it."""
    obs = env.reset()
    finished = torch.zeros(env.num_envs, dtype=torch.long)
    collisions = torch.zeros(env.num_envs, dtype=torch.long)
    for step in range(1, max_steps + 1):
        obs, _, term, _, info = env.step(controller(env, obs))
        running = finished == 0
        collisions += info.collisions.long() * running
        finished = torch.where(running & term, step, finished)
    return finished, collisions


@settings(max_examples=30, deadline=None)
@given(shape=st.tuples(*[st.integers(2, 7)] * 3), moves_name=st.sampled_from(list(MOVES)),
       p=st.integers(1, 6), density=st.floats(0.0, 0.6), seed=st.integers(0, 2**16))
def test_corner_delivers_everything_in_pass_mode(shape, moves_name, p, density, seed):
    rng = np.random.default_rng(seed)
    n_maps = 4
    obstacles = rng.random((n_maps, *shape)) < density
    obstacles[:, :2, :2, :2] = False  # room for the env's start-box check; the starts below go anywhere
    starts = rng.integers(0, shape, size=(n_maps, p, 3))
    cfg = EnvConfig(num_particles=p, start_box=1, starts="dataset", moves=moves_name, max_steps=sum(shape) + 5)
    env = SwarmEnv(cfg, make_mapset(obstacles, [[(0, 0, 0)]] * n_maps, starts), num_envs=n_maps)
    finished, _ = run(env, make_baseline("corner"), sum(shape))
    on_target_at_start = (starts == np.array(shape) - 1).all(-1).all(-1)
    # a swarm that starts on t is delivered at reset and terminates on the first step
    assert ((finished >= 1) & (finished <= len(corner_sequence(MOVES[moves_name], shape)))).all()
    assert (finished[torch.from_numpy(on_target_at_start)] == 1).all()


def test_corner_repeats_its_sequence():
    ms = make_mapset(np.zeros((1, 3, 3, 3)), [[(0, 0, 0)]], [[(0, 0, 0)]])
    env = SwarmEnv(EnvConfig(num_particles=1, start_box=0, starts="dataset", moves="face6"), ms, num_envs=1)
    env.reset()
    controller = make_baseline("corner")
    env.steps[:] = 7  # past the 6-move sequence +x +y +z +x +y +z
    assert controller(env, None).item() == FACE6["+y"]


def test_follow_path_follows_the_data_set_path_exactly():
    for mode in ("pass", "block"):
        data = DataConfig(size=[6, 6, 6], max_obstacles=25, max_obstacle_size=4, num_maps=8)
        cfg = EnvConfig(num_particles=1, start_box=0, obstacles=mode)
        maps = generate(data, cfg, seed=3)
        env = SwarmEnv(cfg, maps, num_envs=maps.num_maps)
        obs = env.reset()
        controller = make_baseline("follow_path")
        lengths = maps.path_lengths - 1
        for step in range(1, int(lengths.max()) + 1):
            obs, _, term, _, info = env.step(controller(env, obs))
            moving = torch.from_numpy(step <= lengths)
            assert (info.collisions[moving] == 0).all()  # the path avoids obstacles
            assert term[moving].tolist() == (step == lengths)[step <= lengths].tolist()
            for b in np.flatnonzero(step < lengths):
                assert env.positions[b, 0].tolist() == maps.paths[b, step].tolist()


def test_follow_path_then_the_corner_push():
    # path (0,0,0) -> (1,0,0): one +x, then the corner push +x +y +z ... for the particle at (0,1,0)
    ms = make_mapset(np.zeros((1, 3, 3, 3)), [[(0, 0, 0), (1, 0, 0)]], [[(0, 0, 0), (0, 1, 0)]])
    env = SwarmEnv(EnvConfig(num_particles=2, start_box=1, starts="dataset", moves="face6"), ms, num_envs=1)
    obs = env.reset()
    controller = make_baseline("follow_path")
    actions = []
    for _ in range(4):
        actions.append(controller(env, obs).item())
        obs, *_ = env.step(torch.tensor(actions[-1:]))
    assert actions == [FACE6["+x"], FACE6["+x"], FACE6["+y"], FACE6["+z"]]


def test_follow_path_rejects_paths_outside_the_move_set():
    ms = make_mapset(np.zeros((1, 3, 3, 3)), [[(0, 0, 0), (1, 1, 0)]], [[(0, 0, 0)]])  # a diagonal step
    env = SwarmEnv(EnvConfig(num_particles=1, start_box=0, starts="dataset", moves="face6"), ms, num_envs=1)
    with pytest.raises(ValueError, match="env.moves='face6'"):
        make_baseline("follow_path")(env, env.reset())


def gathering_trace(name, starts, steps, size=3, moves="face6", **kwargs):
    """Actions of a gathering controller on an obstacle-free size^3 map in block mode, and the delivered
    flags after each step but the last (the env resets on termination)."""
    ms = make_mapset(np.zeros((1, size, size, size)), [[(0, 0, 0)]], [starts])
    cfg = EnvConfig(num_particles=len(starts), start_box=size - 1, starts="dataset", moves=moves, obstacles="block")
    env = SwarmEnv(cfg, ms, num_envs=1)
    obs = env.reset()
    controller = make_baseline(name, **kwargs)
    actions, delivered = [], []
    for _ in range(steps):
        actions.append(controller(env, obs).item())
        delivered.append(env.delivered[0].tolist())
        obs, *_ = env.step(torch.tensor(actions[-1:]))
    return actions, delivered[1:]


# face6 on 3x3x3: steps to t are the L1 gaps; particle 0 at (0,2,0) is 4 steps away, particle 1 at (1,0,0) 5
TRACE_STARTS = [(0, 2, 0), (1, 0, 0)]


def test_static_shortest_path_hand_trace():
    # Track particle 1 (farthest) along its shortest path by lowest action index: +x, +y, +y (particle 0 is
    # clamped at y = 2 meanwhile), +z, +z: particle 1 is on t after 5 steps, particle 0 at (1,2,2). Then +x.
    actions, delivered = gathering_trace("static_shortest_path", TRACE_STARTS, 6)
    assert actions == [FACE6["+x"], FACE6["+y"], FACE6["+y"], FACE6["+z"], FACE6["+z"], FACE6["+x"]]
    assert delivered[4] == [False, True]


def test_move_to_extremum_hand_trace():
    # Greedy descent of the summed steps to t, 4 + 5 = 9. +x: 3 + 4 = 7 (ties +z, lowest index wins).
    # From (1,2,0), (2,0,0): +x 2+4, +y 3+3, +z 2+3 -> +z (5). From (1,2,1), (2,0,1): +z again (3).
    # From (1,2,2), (2,0,2): +x and +y both give 2 -> +x delivers particle 0. Then +y, +y for particle 1.
    actions, delivered = gathering_trace("move_to_extremum", TRACE_STARTS, 6)
    assert actions == [FACE6["+x"], FACE6["+z"], FACE6["+z"], FACE6["+x"], FACE6["+y"], FACE6["+y"]]
    assert delivered[3] == [True, False]
    # Without the greedy phase it tracks the largest L1 gap (particle 1); under face6 that is the farthest
    # particle too, so the trace is static_shortest_path's.
    actions, _ = gathering_trace("move_to_extremum", TRACE_STARTS, 6, greedy=False)
    assert actions == [FACE6["+x"], FACE6["+y"], FACE6["+y"], FACE6["+z"], FACE6["+z"], FACE6["+x"]]


def test_gathering_algorithms_pick_different_particles():
    # paper12 on 4x4x4: particle 0 at (1,1,3) has gaps (2,2,0), L1 4 but 2 steps via (1,1,0); particle 1 at
    # (3,3,0) has gaps (0,0,3), L1 3 and 3 steps. static_shortest_path tracks particle 1 (+z, action 4),
    # move_to_extremum the largest L1 gap, particle 0 ((1,1,0), action 6).
    starts = [(1, 1, 3), (3, 3, 0)]
    assert gathering_trace("static_shortest_path", starts, 1, size=4, moves="paper12")[0] == [4]
    assert gathering_trace("move_to_extremum", starts, 1, size=4, moves="paper12", greedy=False)[0] == [6]


def connected_block_maps(rng, shape, moves, n_maps, p):
    """Random maps whose free voxels form one strongly connected set under `moves`, and P free starts each."""
    obstacles, starts = [], []
    while len(obstacles) < n_maps:
        grid = rng.random(shape) < 0.3
        grid[:2, :2, :2] = False
        grid[-1, -1, -1] = False
        free = ~grid
        _, labels = connected_components(grid_graph(free, moves), directed=True, connection="strong")
        if len(np.unique(labels[free.reshape(-1)])) != 1:
            continue
        cells = np.argwhere(free)
        obstacles.append(grid)
        starts.append(cells[rng.choice(len(cells), size=p, replace=False)])
    return np.stack(obstacles), np.stack(starts)


@pytest.mark.parametrize("name", ["static_shortest_path", "move_to_extremum"])
@pytest.mark.parametrize("moves_name", ["paper12", "face6"])
def test_gathering_delivers_everything_on_connected_maps(name, moves_name):
    rng = np.random.default_rng(7)
    shape, p, n_maps = (5, 5, 4), 4, 12
    moves = MOVES[moves_name]
    obstacles, starts = connected_block_maps(rng, shape, moves, n_maps, p)
    # the bound of docs/baselines.md, from distances computed independently by scipy
    far = [dijkstra(grid_graph(~g, -moves), indices=np.ravel_multi_index(np.array(shape) - 1, shape))[~g.reshape(-1)]
           .max() for g in obstacles]
    bound = torch.tensor([p * int(d) * (2 if name == "move_to_extremum" else 1) for d in far])
    cfg = EnvConfig(num_particles=p, start_box=1, starts="dataset", moves=moves_name, obstacles="block",
                    max_steps=int(bound.max()) + 1)
    env = SwarmEnv(cfg, make_mapset(obstacles, [[(0, 0, 0)]] * n_maps, starts), num_envs=n_maps)
    finished, _ = run(env, make_baseline(name), int(bound.max()))
    assert ((finished >= 1) & (finished <= bound)).all()


def test_compaction_needs_pass_mode():
    ms = make_mapset(np.zeros((1, 3, 3, 3)), [[(0, 0, 0)]], [[(0, 0, 0)]])
    env = SwarmEnv(EnvConfig(num_particles=1, start_box=0, starts="dataset", obstacles="block"), ms, num_envs=1)
    with pytest.raises(ValueError, match="env.obstacles='pass'"):
        make_baseline("compaction")(env, env.reset())


def test_random_controller_is_seeded_and_leaves_the_env_stream_alone():
    ms = make_mapset(np.zeros((1, 4, 4, 4)), [[(0, 0, 0)]], [[(0, 0, 0)]])
    env = SwarmEnv(EnvConfig(num_particles=1, start_box=1), ms, num_envs=64)
    obs = env.reset()
    state = env.generator.get_state()
    a, b = make_baseline("random", seed=3)(env, obs), make_baseline("random", seed=3)(env, obs)
    assert torch.equal(a, b) and a.dtype == torch.long
    assert 0 <= int(a.min()) and int(a.max()) < env.num_actions and len(a.unique()) > 1
    assert torch.equal(env.generator.get_state(), state)


def test_unknown_controller_name():
    with pytest.raises(ValueError, match=", ".join(BASELINES)):
        make_baseline("greedy")


def test_eval_controller_values_are_the_baselines_and_the_checkpoint():
    assert CONTROLLERS == ("checkpoint", *BASELINES)


def test_make_controller_takes_its_arguments_from_the_config():
    random = make_controller(Config(seed=7, eval=EvalConfig(controller="random")))
    assert isinstance(random, RandomController) and random.seed == 7
    oracle = make_controller(Config(eval=EvalConfig(controller="oracle", oracle_budget=123)))
    assert isinstance(oracle, OracleController) and oracle.budget == 123
    with pytest.raises(ConfigError, match="eval.controller=checkpoint needs eval.checkpoint="):
        make_controller(Config(eval=EvalConfig(controller="checkpoint")))


@pytest.mark.parametrize("mode", ["pass", "block"])
@pytest.mark.parametrize("moves_name", ["paper12", "face6"])
def test_safe_actions_are_the_moves_the_reference_env_counts_no_collision_for(mode, moves_name):
    """On random 5^3 maps with 4 particles, along a random walk (so in pass mode particles also sit inside
    obstacles, and some get delivered): an action is safe iff the plain reference env, stepped with it from the
    same state, counts no collision; where none is, every action is allowed."""
    rng = np.random.default_rng(3)
    n_maps, p, shape = 8, 4, (5, 5, 5)
    moves = MOVES[moves_name]
    obstacles = rng.random((n_maps, *shape)) < 0.3
    obstacles[:, -1, -1, -1] = False
    starts = np.stack([np.argwhere(~g)[rng.choice(int((~g).sum()), p, replace=False)] for g in obstacles])
    cfg = EnvConfig(num_particles=p, start_box=4, starts="dataset", moves=moves_name, obstacles=mode, max_steps=100)
    env = SwarmEnv(cfg, make_mapset(obstacles, [[(0, 0, 0)]] * n_maps, starts), num_envs=n_maps)
    env.reset()
    refs = []
    for b in range(n_maps):
        refs.append(ReferenceSwarmEnv(obstacles[int(env.map_index[b])], np.zeros((0, 3)), moves, 100, mode))
        refs[b].reset(starts[int(env.map_index[b])])
    seen_unsafe = 0
    for _ in range(12):
        expected = np.array([[copy.deepcopy(ref).step(a)[4][2] == 0 for a in range(len(moves))] for ref in refs])
        seen_unsafe += int((~expected).sum())
        expected[~expected.any(1)] = True
        np.testing.assert_array_equal(safe_actions(env).numpy(), expected)
        row = rng.integers(len(moves), size=n_maps)
        _, _, term, trunc, _ = env.step(torch.from_numpy(row))
        assert not (term | trunc).any()  # the references do not follow resets
        for b, ref in enumerate(refs):
            ref.step(int(row[b]))
    assert seen_unsafe > 0


class FixedLogits(torch.nn.Module):
    """A stand-in policy network: the same logits for every observation."""

    def __init__(self, logits):
        super().__init__()
        self.logits = torch.tensor(logits)

    def forward(self, obs):
        b = obs.shape[0]
        return self.logits.expand(b, -1), torch.zeros(b)

    act = ActorCritic.act  # the real network's sampling and masking, over these logits


def one_particle_env(obstacle_cells, start, num_envs=1):
    grid = np.zeros((1, 3, 3, 3), dtype=bool)
    for cell in obstacle_cells:
        grid[(0, *cell)] = True
    cfg = EnvConfig(num_particles=len(start), start_box=2, starts="dataset", moves="face6")
    env = SwarmEnv(cfg, make_mapset(grid, [[(0, 0, 0)]], [start]), num_envs=num_envs)
    return env, env.reset()


def test_the_shielded_policy_takes_its_own_best_safe_move():
    # face6: +x, -x, +y, -y, +z, -z. One particle at (0,0,0), an obstacle at (1,0,0): only +x collides (-x, -y, -z
    # are clamped at the border, no collision). The policy prefers +x, then +z.
    env, obs = one_particle_env([(1, 0, 0)], [(0, 0, 0)], num_envs=400)
    assert safe_actions(env)[0].tolist() == [False, True, True, True, True, True]
    net = FixedLogits([3.0, 0.0, 1.0, 0.0, 2.0, 0.0])
    assert (PolicyController(net, greedy=True)(env, obs) == FACE6["+x"]).all()
    assert (PolicyController(net, greedy=True, shield=True)(env, obs) == FACE6["+z"]).all()
    # Sampled: +x never, the others in the ratios of their probabilities (e^2 : e : 1 : 1 : 1, over 400 draws)
    torch.manual_seed(0)
    counts = torch.bincount(PolicyController(net, greedy=False, shield=True)(env, obs), minlength=6).float()
    expected = torch.tensor([0.0, 1.0, np.e, 1.0, np.e**2, 1.0])
    expected = 400 * expected / expected.sum()
    assert counts[0] == 0 and ((counts - expected).abs() <= 4 * expected.sqrt() + 1).all(), counts


def test_where_every_move_collides_the_shield_allows_them_all():
    # Block mode, 5^3, an obstacle in the centre and a particle on each of its six faces: every action refuses one.
    grid = np.zeros((1, 5, 5, 5), dtype=bool)
    grid[0, 2, 2, 2] = True
    faces = [(1, 2, 2), (3, 2, 2), (2, 1, 2), (2, 3, 2), (2, 2, 1), (2, 2, 3)]
    cfg = EnvConfig(num_particles=6, start_box=4, starts="dataset", moves="face6", obstacles="block")
    env = SwarmEnv(cfg, make_mapset(grid, [[(0, 0, 0)]], [faces]), num_envs=1)
    obs = env.reset()
    assert safe_actions(env).all()
    net = FixedLogits([0.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    assert PolicyController(net, greedy=True, shield=True)(env, obs).item() == FACE6["-y"]


def test_the_shield_needs_a_controller_that_scores_every_action():
    assert validate(Config(eval=EvalConfig(controller="descend", shield=True))).eval.shield
    with pytest.raises(ConfigError, match=r"^eval.shield=true needs .*checkpoint, descend.*follow_path"):
        validate(Config(eval=EvalConfig(controller="follow_path", shield=True)))


class XFlipper(torch.nn.Module):
    """A stand-in policy that reads the (paper) observation: +x from x = 0, -x from anywhere else, then +y. Greedy, it
    2-cycles between x = 0 and x = 1 forever: the loop `eval.avoid_revisits` exists to break."""

    def forward(self, obs):
        x = (obs[:, 0] >= 2).any(3).any(2).float().argmax(1)  # (B,) the particle's x
        logits = torch.zeros(obs.shape[0], 6)
        logits[:, FACE6["+y"]] = 1.0
        logits[:, FACE6["+x"]] = torch.where(x == 0, 3.0, 0.0)
        logits[:, FACE6["-x"]] = torch.where(x == 0, 0.0, 3.0)
        return logits, torch.zeros(obs.shape[0])

    act = ActorCritic.act


def greedy_trace(controller, steps):
    env, obs = one_particle_env([], [(0, 0, 0)])
    trace = [tuple(env.positions[0, 0].tolist())]
    for _ in range(steps):
        obs, *_ = env.step(controller(env, obs))
        trace.append(tuple(env.positions[0, 0].tolist()))
    return trace


def test_avoid_revisits_breaks_a_greedy_two_cycle_by_hand():
    # Unguarded: (0,0,0) <-> (1,0,0). Guarded, traced by hand (face6 order +x, -x, +y, -y, +z, -z; ties: lowest index):
    # at (1,0,0) -x returns to (0,0,0), so +y; at (0,1,0) +x returns to (1,1,0), so +y; at (1,2,0) -x returns and +y is
    # clamped in place (a revisit too), so the first 0-logit action, +x; at (2,2,0) -x and +y revisit and +x is
    # clamped, so -y; at (2,1,0) -x, +y, +x revisit, -y leads on to (2,0,0).
    assert greedy_trace(PolicyController(XFlipper(), greedy=True), 4) == [(0, 0, 0), (1, 0, 0)] * 2 + [(0, 0, 0)]
    assert greedy_trace(PolicyController(XFlipper(), greedy=True, avoid_revisits=True), 8) == [
        (0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 2, 0), (1, 2, 0), (2, 2, 0), (2, 1, 0), (2, 0, 0)]


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**16), mode=st.sampled_from(["pass", "block"]), shield=st.booleans(),
       controller=st.sampled_from(["policy", "descend"]))
def test_avoid_revisits_returns_to_a_state_only_where_every_move_does(seed, mode, shield, controller):
    """Greedy controllers under the guard on random maps: each step leads to a state the episode has not seen, unless
    every action's successor (stepped in the plain reference env) is one it has seen; with the shield, among the safe
    actions where one is safe. A fixed-logits greedy policy is the hardest case: it repeats one push into a face."""
    data = DataConfig(size=[5, 5, 5], max_obstacles=10, max_obstacle_size=3, num_maps=4)
    cfg = EnvConfig(num_particles=3, start_box=2, obstacles=mode, target="random", max_steps=25)
    maps = generate(data, cfg, seed=seed)
    env = SwarmEnv(cfg, maps, num_envs=maps.num_maps, seed=seed)
    obs = env.reset()
    logits = torch.randn(len(env.moves), generator=torch.Generator().manual_seed(seed)).tolist()
    act = (PolicyController(FixedLogits(logits), greedy=True, shield=shield, avoid_revisits=True)
           if controller == "policy" else make_baseline("descend", shield=shield, avoid_revisits=True))
    moves = env.moves.numpy()
    history = [{env.positions[b].numpy().tobytes()} for b in range(env.num_envs)]
    for _ in range(cfg.max_steps):
        before = env.positions.clone()
        targets = env.target.numpy().copy()
        actions = act(env, obs)
        for b in range(env.num_envs):
            ref = ReferenceSwarmEnv(maps.obstacles[env.map_index[b]], [], moves, cfg.max_steps, mode,
                                    target=targets[b])
            successors, safe = [], []
            for a in range(len(moves)):
                ref.reset(before[b].numpy())
                *_, terms = ref.step(a)
                successors.append(np.array(ref.positions, dtype=np.int64).tobytes())
                safe.append(terms[2] == 0 or not shield)  # terms[2]: the step's collisions of undelivered particles
            candidates = [a for a in range(len(moves)) if safe[a]] if any(safe) else list(range(len(moves)))
            chosen = successors[int(actions[b])]
            assert int(actions[b]) in candidates
            if chosen in history[b]:
                assert all(successors[a] in history[b] for a in candidates), (b, int(actions[b]))
            history[b].add(chosen)
        obs, _, term, trunc, _ = env.step(actions)
        for b in torch.nonzero(term | trunc).flatten().tolist():  # a new episode: a new history
            history[b] = {env.positions[b].numpy().tobytes()}


def test_avoid_revisits_needs_a_controller_that_scores_every_action():
    assert validate(Config(eval=EvalConfig(controller="descend", avoid_revisits=True))).eval.avoid_revisits
    with pytest.raises(ConfigError, match=r"^eval.avoid_revisits=true needs .*checkpoint, descend.*compaction"):
        validate(Config(eval=EvalConfig(controller="compaction", avoid_revisits=True)))


def descend_trace(shield, steps):
    # face6 on a 3x2x2 map in pass mode, a wall filling x = 1, one particle at (0,0,0), t = (2,1,1). Every path
    # crosses the wall once: D(0,0,0) = 4 + w with w = potential_collision_cost.
    grid = np.zeros((1, 3, 2, 2), dtype=bool)
    grid[0, 1] = True
    cfg = EnvConfig(num_particles=1, start_box=0, starts="dataset", moves="face6", max_steps=20)
    env = SwarmEnv(cfg, make_mapset(grid, [[(0, 0, 0)]], [[(0, 0, 0)]]), num_envs=1)
    obs, controller = env.reset(), make_baseline("descend", shield=shield)
    actions, collisions, delivered = [], 0, False
    for _ in range(steps):
        actions.append(controller(env, obs).item())
        obs, _, term, _, info = env.step(torch.tensor(actions[-1:]))
        collisions += int(info.collisions[0])
        delivered |= bool(term[0])
    return actions, collisions, delivered


def test_descend_pays_for_the_collisions_of_a_move():
    # face6 on 3^3, one particle at (0,0,0), an obstacle at (1,0,0). After +x, +y or +z the cost to t is 5 alike,
    # so only the collision the move itself costs (w) tells them apart: +y (the lowest-index free one), not +x.
    env, obs = one_particle_env([(1, 0, 0)], [(0, 0, 0)])
    assert make_baseline("descend")(env, obs).item() == FACE6["+y"]


def test_descend_hand_trace_and_its_shield():
    # Unshielded: +x, +y, +z all have value 1 + ... = 4 + w (into the wall: 1 + w + D(1,0,0) = 1 + w + 3; sideways:
    # 1 + D(0,1,0) = 1 + 3 + w), the lowest index wins: +x into the wall, then +x out (3 against 3 + w for +y inside
    # it), +y, +z: delivered in 4 steps with one collision.
    assert descend_trace(False, 4) == ([FACE6["+x"], FACE6["+x"], FACE6["+y"], FACE6["+z"]], 1, True)
    # Shielded, +x is ruled out: +y (4 + w, beside staying at 5 + w), then +z to (0,1,1) (3 + w), where every safe
    # move stays or goes back (staying: 3 + w, lowest index -x). It never collides and never arrives: the price
    # of a one-step shield behind a wall the swarm must cross.
    assert descend_trace(True, 6) == ([FACE6["+y"], FACE6["+z"], *[FACE6["-x"]] * 4], 0, False)


def stacked_env(seed: int, num_envs: int = 8):
    """Random 7^3 maps, pass mode, ego views of the free-path field, 4 particles stacked on one free voxel per map
    that has an obstacle-free path to t; returns env, obs and each map's fewest free moves to t (scipy Dijkstra)."""
    rng = np.random.default_rng(seed)
    moves = MOVES["paper12"]
    grids, starts, lengths = [], [], []
    while len(grids) < num_envs:
        grid = rng.random((7, 7, 7)) < 0.25
        grid[-1, -1, -1] = False
        free = np.flatnonzero(~grid.reshape(-1))
        start = np.unravel_index(rng.choice(free), grid.shape)
        # distances *to* t: from t over the reversed moves
        to_target = dijkstra(grid_graph(~grid, -moves), indices=grid.size - 1)
        length = to_target[np.ravel_multi_index(start, grid.shape)]
        if np.isfinite(length) and length > 0:
            grids.append(grid)
            starts.append([start] * 4)
            lengths.append(int(length))
    cfg = EnvConfig(num_particles=4, start_box=6, starts="dataset", obs="ego", potential_collision_cost=1000.0,
                    max_steps=60)
    env = SwarmEnv(cfg, make_mapset(np.stack(grids), [[(0, 0, 0)]] * num_envs, starts), num_envs=num_envs)
    return env, env.reset(), lengths


def test_a_stack_handed_to_the_descent_reaches_t_along_a_free_shortest_path():
    # The network always asks for the same move (mostly a useless one); once stacked (here: from the first step), the
    # swarm must instead arrive in exactly the fewest obstacle-free moves to t, with no collision.
    env, obs, lengths = stacked_env(seed=3)
    policy = PolicyController(FixedLogits([5.0] + [0.0] * 11), greedy=True, stack_descend=True)
    arrived, collisions = torch.full((env.num_envs,), -1), torch.zeros(env.num_envs)
    for step in range(1, env.max_steps + 1):
        obs, _, terminated, truncated, info = env.step(policy(env, obs))
        collisions += torch.where(arrived < 0, info.collisions, 0)
        arrived = torch.where((arrived < 0) & terminated, step, arrived)
    assert arrived.tolist() == lengths and (collisions == 0).all()


def test_stack_descend_leaves_a_spread_swarm_to_the_network_and_its_random_stream():
    env, obs, _ = stacked_env(seed=4)
    env.positions[:, 1] = (env.positions[:, 0] + 1).clamp(max=6)  # particle 1 beside the others: not stacked
    env.positions[:, 1] = torch.where(env.positions[:, 1] == env.positions[:, 0], 0, env.positions[:, 1])
    net = FixedLogits([1.0, 0.5, 2.0] + [0.0] * 9)
    torch.manual_seed(0)
    plain = PolicyController(net, greedy=False)(env, obs)
    torch.manual_seed(0)
    assert torch.equal(PolicyController(net, greedy=False, stack_descend=True)(env, obs), plain)


def test_stack_descend_needs_an_ego_policy():
    assert validate(Config(env=EnvConfig(obs="ego"), eval=EvalConfig(stack_descend=True))).eval.stack_descend
    for env, controller in [(EnvConfig(obs="ego"), "descend"), (EnvConfig(), "checkpoint")]:
        with pytest.raises(ConfigError, match=r"^eval.stack_descend=true .* needs eval.controller=checkpoint and "
                                              r"env.obs=ego"):
            validate(Config(env=env, eval=EvalConfig(controller=controller, stack_descend=True)))


def held_choice(env, b: int) -> int:
    """eval.hold_hand_off's action for env b, restated one particle and one action at a time: the undelivered
    particle with the lowest cost-to-go (ties: lowest index) takes the action with its lowest Bellman value (the
    collision price plus the cost after the move), ties broken by the others' summed value, then by action index."""
    w = env.cfg.potential_collision_cost
    positions, active = env.positions[b:b + 1], [not d for d in env.delivered[b].tolist()]
    costs = [float(env.cost_at(positions[:, p])[0]) if active[p] else float("inf") for p in range(len(active))]
    nearest = costs.index(min(costs))
    value = {}
    for p in range(len(active)):
        for a in range(env.num_actions):
            dest, hit = env.successors(positions[:, p], env.map_index[b:b + 1], env.moves[a:a + 1])
            value[p, a] = float(env.cost_at(dest, env.map_index[b:b + 1])[0]) + w * float(hit[0])
    own = [value[nearest, a] for a in range(env.num_actions)]
    candidates = [a for a in range(env.num_actions) if own[a] == min(own)]
    others = {a: sum(value[p, a] for p in range(len(active)) if active[p] and p != nearest) for a in candidates}
    return min(candidates, key=lambda a: (others[a], a))


def test_a_held_hand_off_tracks_the_nearest_particle_once_a_drift_splits_the_stack():
    # The swarm is stacked at the first decision (handed off), then two particles are moved off the stack, as a
    # kick would: the held hand-off must take the field's tracking action, restated by hand; the hand-off without
    # the hold (eval.hold_hand_off=false), and a controller that never saw the stack, give the network's.
    env, obs, lengths = stacked_env(seed=5)
    net = FixedLogits([5.0] + [0.0] * 11)
    held, unheld = (PolicyController(net, greedy=True, stack_descend=True, hold_hand_off=h) for h in (True, False))
    first = held(env, obs)
    assert torch.equal(first, unheld(env, obs))  # stacked: both descend
    obs, *_ = env.step(first)
    rng = np.random.default_rng(0)
    grids = env.obstacles[env.map_index].numpy()
    for b in range(env.num_envs):
        free = np.argwhere(~grids[b])
        for p in (1, 2):
            env.positions[b, p] = torch.as_tensor(free[rng.integers(len(free))])
    obs = env.observe(env.positions, env.map_index)
    live = [b for b in range(env.num_envs) if lengths[b] > 1 and not bool(env.stack()[0][b])]
    assert len(live) >= 5, live
    tracked, plain = held(env, obs), unheld(env, obs)
    fresh = PolicyController(net, greedy=True, stack_descend=True)(env, obs)
    assert [int(tracked[b]) for b in live] == [held_choice(env, b) for b in live]
    assert all(int(plain[b]) == 0 and int(fresh[b]) == 0 for b in live)
    assert any(held_choice(env, b) != 0 for b in live)  # the check can tell the two apart


def test_the_holds_ablation_needs_the_hand_off():
    assert not validate(Config(env=EnvConfig(obs="ego"), eval=EvalConfig(stack_descend=True,
                                                                         hold_hand_off=False))).eval.hold_hand_off
    with pytest.raises(ConfigError, match=r"^eval.hold_hand_off=false .* needs eval.stack_descend=true"):
        validate(Config(env=EnvConfig(obs="ego"), eval=EvalConfig(hold_hand_off=False)))
