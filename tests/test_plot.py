"""Episode figures: recorded trajectories against a plain reference replay, the last positions of a
finished episode (which the env's auto-reset overwrites), and the CLI's files and one-line errors."""

import numpy as np
import pytest
import torch
from PIL import Image

from swarm_ppo.core.config import Config, DataConfig, EnvConfig, EvalConfig
from swarm_ppo.core.moves import MOVES
from swarm_ppo.env.reference import ReferenceSwarmEnv
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.figures.plot import controller_label, main, plot_episode, rollout_trajectory
from swarm_ppo.learn.train import train
from swarm_ppo.maps.dataset import generate
from tests.conftest import make_mapset
from tests.test_train import SMOKE, compose_config

PX, PXY, PXZ, PYZ = 0, 6, 8, 10  # paper12 indices of +x, +x+y, +x+z, +y+z


def scripted(actions):
    def controller(env, obs):
        return torch.tensor([actions[int(env.steps[0])]])

    return controller


def test_last_positions_of_a_finished_episode():
    # 4^3, particles at (0,0,0) and (0,1,0); by hand: +x, +y+z, +x+z, +x+y, +y+z delivers both to (3,3,3)
    # at step 5, after which the env resets them to their starts.
    obstacles = np.zeros((2, 4, 4, 4), dtype=bool)
    path = [(0, 0, 0), (1, 0, 0), (2, 0, 0), (3, 0, 0), (3, 1, 1), (3, 2, 2), (3, 3, 3)]
    maps = make_mapset(obstacles, [[(0, 0, 0)], path], [[(0, 0, 0), (0, 0, 1)], [(0, 0, 0), (0, 1, 0)]])
    env = SwarmEnv(EnvConfig(num_particles=2, start_box=1), maps, num_envs=3)  # random starts, 3 envs
    episode = rollout_trajectory(env, scripted([PX, PYZ, PXZ, PXY, PYZ]), map_index=1)
    hand = [[(0, 0, 0), (0, 1, 0)], [(1, 0, 0), (1, 1, 0)], [(1, 1, 1), (1, 2, 1)], [(2, 1, 2), (2, 2, 2)],
            [(3, 2, 2), (3, 3, 2)], [(3, 3, 3), (3, 3, 3)]]
    assert episode.positions.tolist() == [[list(p) for p in step] for step in hand]
    assert episode.reached_all and episode.steps == 5 and episode.actions.tolist() == [PX, PYZ, PXZ, PXY, PYZ]
    assert episode.path.tolist() == [list(p) for p in path] and episode.map_index == 1


@pytest.mark.parametrize("mode", ["pass", "block"])
@pytest.mark.parametrize("max_steps", [None, 4])
def test_trajectories_equal_a_reference_replay(mode, max_steps):
    env_cfg = EnvConfig(num_particles=3, obstacles=mode, max_steps=max_steps)
    maps = generate(DataConfig(size=[6, 6, 6], max_obstacles=10, max_obstacle_size=4), env_cfg, seed=5, num_maps=6)
    g = torch.Generator().manual_seed(1)
    forward = torch.tensor([PX, 2, 4, PXY, PXZ, PYZ])  # the moves that increase a coordinate

    def towards_t(env, obs):  # mostly forward moves, so that most episodes end on t, some on the time limit
        if torch.rand(1, generator=g) < 0.8:
            return forward[torch.randint(0, 6, (1,), generator=g)]
        return torch.randint(0, 12, (1,), generator=g)

    reached = 0
    for i in range(maps.num_maps):
        episode = rollout_trajectory(maps, towards_t, i, env_cfg)
        ref = ReferenceSwarmEnv(maps.obstacles[i], maps.paths[i, : maps.path_lengths[i]], MOVES["paper12"],
                                max_steps or 38, mode)
        ref.reset(maps.starts[i])
        assert episode.positions[0].tolist() == [list(p) for p in ref.positions]
        for t, action in enumerate(episode.actions):
            _, reward, terminated, truncated, terms = ref.step(int(action))
            assert episode.positions[t + 1].tolist() == [list(p) for p in ref.positions], (i, t)
            assert episode.rewards[t] == pytest.approx(reward, abs=1e-3)
            assert episode.collisions[t] == terms[2]
            assert terminated or truncated or t < episode.steps - 1  # the episode ends exactly when the reference does
        assert terminated or truncated
        assert episode.reached_all == terminated
        reached += terminated
    assert (reached > 0) if max_steps is None else reached == 0  # 6^3 needs >= 8 moves from the start box


def test_controller_sees_the_chosen_map():
    # A controller that follows env.maps' optimal path from (0,0,0) must walk particle 0 along map i's path.
    env_cfg = EnvConfig(num_particles=2)
    maps = generate(DataConfig(size=[6, 6, 6]), env_cfg, seed=2, num_maps=4)
    moves = torch.from_numpy(MOVES["paper12"])

    def follow_path(env, obs):
        path = torch.from_numpy(env.maps.paths[int(env.map_index[0])].astype(np.int64))
        k = min(int(env.steps[0]), int(env.maps.path_lengths[int(env.map_index[0])]) - 2)
        return (moves == path[k + 1] - path[k]).all(1).nonzero()[0]

    for i in (1, 3):
        episode = rollout_trajectory(maps, follow_path, i, env_cfg)
        length = int(maps.path_lengths[i])
        np.testing.assert_array_equal(episode.positions[:length, 0], maps.paths[i, :length])


def test_plot_episode_writes_a_png(tmp_path):
    obstacles = np.zeros((1, 3, 3, 3), dtype=bool)
    obstacles[0, 1, 1, 1] = True
    maps = make_mapset(obstacles, [[(0, 0, 0), (1, 1, 0), (2, 2, 1), (2, 2, 2)]], [[(0, 0, 0)]])
    episode = rollout_trajectory(maps, scripted([PXY, PXZ, PYZ]), 0, EnvConfig(num_particles=1, start_box=1))
    out = plot_episode([episode, episode], tmp_path / "a" / "fig.png", "two panels")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert Image.open(out).size[0] > 1.8 * Image.open(out).size[1]  # side by side
    assert [p.name for p in out.parent.iterdir()] == ["fig.png"]  # no temporary file left behind


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("run")
    train(compose_config("experiment=exp1", *SMOKE, "logger.tensorboard=false"), run)
    return run


def test_cli_draws_a_checkpoint_episode(smoke_run, tmp_path, capsys):
    out = tmp_path / "fig.png"
    main(["--checkpoint", str(smoke_run), "--map-index", "2", "--out", str(out), "--gif", "--greedy",
          "eval.num_maps=4"])
    assert capsys.readouterr().out.split() == [str(out), str(out.with_suffix(".gif"))]
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    gif = Image.open(out.with_suffix(".gif"))
    assert gif.format == "GIF" and 2 <= gif.n_frames <= 11  # start + one frame per step, env.max_steps=10


def test_cli_draws_a_baseline_controller(tmp_path, capsys):
    pytest.importorskip("swarm_ppo.control.baselines")
    out = tmp_path / "corner.png"
    main(["--controller", "corner", "--experiment", "exp1", "--map-index", "1", "--out", str(out), "eval.num_maps=3"])
    assert capsys.readouterr().out.split() == [str(out)] and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("args, message", [
    (["--map-index", "7", "eval.num_maps=4"], "map index 7 is out of range: the maps hold 4"),
    (["env.nope=1"], "unknown config key 'env.nope'"),
    (["--experiment", "exp2"], "a checkpoint brings its own config"),
    (["--out", "fig.jpg"], "must end in .png"),
    (["--controller", "teleport"], "invalid choice: 'teleport'"),
    (["data.size=[12,12,12]"], "incompatible config (data.size"),
])
def test_cli_bad_input_fails_with_one_line(smoke_run, tmp_path, capsys, args, message):
    argv = ["--checkpoint", str(smoke_run), "--out", str(tmp_path / "fig.png"), *args]
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and err.startswith("error: ") and err.count("\n") == 1 and message in err, err
    assert list(tmp_path.iterdir()) == []


def test_cli_missing_checkpoint(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["--checkpoint", str(tmp_path / "nope"), "--out", str(tmp_path / "fig.png")])
    assert "no such file" in capsys.readouterr().err and list(tmp_path.iterdir()) == []


def test_rollout_rejects_a_bad_map_index():
    maps = make_mapset(np.zeros((1, 3, 3, 3), dtype=bool), [[(0, 0, 0)]], [[(0, 0, 0)]])
    with pytest.raises(ValueError, match="out of range"):
        rollout_trajectory(maps, scripted([0]), 1, EnvConfig(num_particles=1, start_box=1))


def test_the_figure_title_says_which_controller_acted_and_whether_shielded():
    shielded_descent = Config(eval=EvalConfig(controller="descend", shield=True))
    assert controller_label(shielded_descent) == "controller descend, shielded"
    assert controller_label(Config(eval=EvalConfig(controller="corner"))) == "controller corner"
    run = Config(eval=EvalConfig(checkpoint="outputs/nav5/checkpoints/latest.pt", greedy=True, shield=True))
    assert controller_label(run) == "policy nav5 (greedy actions, shielded)"
    exported = Config(eval=EvalConfig(checkpoint="experiments/results/nav/run7/policy.pt", avoid_revisits=True,
                                      stack_descend=True))
    assert controller_label(exported) == "policy run7 (sampled actions, no revisits, stacks descend)"
    assert controller_label(Config(eval=EvalConfig(checkpoint="experiments/models/nav5.pt"))) == \
        "policy nav5 (sampled actions)"


def test_a_map_more_solid_than_free_is_drawn_as_its_free_voxels():
    """A vessel in tissue: the solid would hide the flow and the particles inside, so its free voxels (the lumen)
    are drawn instead, one cube each; a mostly free map draws its obstacles as before."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from swarm_ppo.figures.plot import draw_map

    solid = np.ones((6, 6, 6), dtype=bool)
    solid[:, 2, 2] = solid[5, :, 2] = False  # an L-shaped tube of 11 voxels
    for grid, inverted, cubes in ((solid, True, 11), (~solid, False, 11)):
        ax = Figure().add_subplot(projection="3d")
        assert draw_map(ax, grid, np.zeros((0, 3)), np.array([5, 5, 2])) is inverted
        assert len(ax.collections) == cubes + 1  # one Poly3DCollection per cube, and the target's marker
