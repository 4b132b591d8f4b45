"""Gymnasium front end: both API checkers, step-for-step equality with a SwarmEnv built here, the
vector env's SAME_STEP autoreset layout, keyword errors, and docs/gym.md as written."""

import re
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from swarm_ppo.core.config import ConfigError, DataConfig, EnvConfig
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.gym import ENV_ID, TERMS, SwarmNavEnv, SwarmNavVectorEnv
from swarm_ppo.maps import dataset

ROOT = Path(__file__).resolve().parent.parent
SB3_SHAPE_WARNING = "unconventional shape"  # SB3 warns on any observation that is neither image nor vector
SWEEP = [0, 2, 4] * 5  # +x, +y, +z: clamping at the far walls collects every particle on t (pass mode)


@pytest.fixture(scope="module")
def setting():
    data = DataConfig(size=[6, 6, 5], num_maps=7, seed=3)
    env = EnvConfig(num_particles=3, max_steps=13)
    return data, env, dataset.generate(data, env)


def actions(n, seed=0):
    """Random moves with sweeps between them, so episodes end both ways: truncated and terminated."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        out += list(rng.integers(0, 12, size=9)) + SWEEP
    return [int(a) for a in out[:n]]


@pytest.mark.parametrize("kwargs", [{}, {"obs": "channels", "obstacles": "block", "moves": "face6"}])
def test_gymnasium_check_env(kwargs):
    env = gymnasium.make(ENV_ID, num_maps=6, render_mode="rgb_array", **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test
        check_env(env.unwrapped)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3 and frame.std() > 0


def test_sb3_check_env():
    env = gymnasium.make(ENV_ID, num_maps=6, num_particles=3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env.unwrapped)
    assert all(SB3_SHAPE_WARNING in str(w.message) for w in caught), [str(w.message) for w in caught]


def test_single_env_trajectory_equals_swarm_env(setting):
    data, env_cfg, maps = setting
    env = gymnasium.make(ENV_ID, maps=maps, size=data.size, num_particles=3, max_steps=13)
    swarm = SwarmEnv(env_cfg, maps, num_envs=1, seed=11)
    expected_obs = swarm.reset()[0].numpy()
    obs, info = env.reset(seed=11)
    np.testing.assert_array_equal(obs, expected_obs)
    ends = {"terminated": 0, "truncated": 0}
    for a in actions(120):
        obs, reward, terminated, truncated, info = env.step(a)
        s_obs, s_reward, s_term, s_trunc, s_info = swarm.step(torch.tensor([a]))
        assert (reward, terminated, truncated) == (s_reward[0].item(), bool(s_term[0]), bool(s_trunc[0]))
        assert [info[k] for k in TERMS] == [getattr(s_info, k)[0].item() for k in TERMS]
        assert info["delivered"] == int(s_info.delivered[0])
        if terminated or truncated:
            np.testing.assert_array_equal(obs, s_info.final_obs[0].numpy())
            ends["terminated" if terminated else "truncated"] += 1
            obs, info = env.reset()  # the episode SwarmEnv already began in place
            assert info["map_index"] == int(swarm.map_index[0])
        np.testing.assert_array_equal(obs, s_obs[0].numpy())
    assert min(ends.values()) >= 2, ends
    # the same seed replays the same episode
    first, _ = env.reset(seed=11)
    np.testing.assert_array_equal(first, expected_obs)


def test_single_env_reset_mid_episode_and_bad_input(setting):
    data, _, maps = setting
    env = SwarmNavEnv(maps=maps, size=data.size, num_particles=3, max_steps=13)
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(0)
    _, info = env.reset(seed=0)
    assert info["map_index"] == 0
    env.step(0)
    assert env.reset()[1]["map_index"] == 1  # mid-episode: the next map, as after an episode's end
    for bad in (-1, 12, 1.5):
        with pytest.raises(ValueError, match="is not in Discrete"):
            env.step(bad)
    with pytest.raises(ValueError, match="reset options are not supported"):
        env.reset(options={"map": 3})


def test_vector_env_equals_swarm_env(setting):
    data, env_cfg, maps = setting
    envs = gymnasium.make_vec(ENV_ID, num_envs=4, maps=maps, size=data.size, num_particles=3, max_steps=13)
    assert isinstance(envs, SwarmNavVectorEnv)  # the vector entry point, not a SyncVectorEnv of copies
    assert envs.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert envs.single_observation_space.shape == (1, 6, 6, 5) and envs.action_space.shape == (4,)
    swarm = SwarmEnv(env_cfg, maps, num_envs=4, seed=5)
    obs, infos = envs.reset(seed=5)
    np.testing.assert_array_equal(obs, swarm.reset().numpy())
    np.testing.assert_array_equal(infos["map_index"], [0, 1, 2, 3])
    streams = np.array([actions(80, seed=i) for i in range(4)]).T  # (T, B)
    finished = 0
    for step_actions in streams:
        obs, rewards, terminated, truncated, infos = envs.step(step_actions)
        before = swarm.map_index.clone()
        s_obs, s_reward, s_term, s_trunc, s_info = swarm.step(torch.from_numpy(step_actions))
        np.testing.assert_array_equal(obs, s_obs.numpy())
        np.testing.assert_array_equal(rewards, s_reward.numpy())
        np.testing.assert_array_equal(terminated, s_term.numpy())
        np.testing.assert_array_equal(truncated, s_trunc.numpy())
        for key in TERMS:
            np.testing.assert_array_equal(infos[key], getattr(s_info, key).numpy())
        done = s_info.done_index.numpy()
        assert ("final_obs" in infos) == bool(len(done))
        if len(done):
            finished += len(done)
            mask = np.zeros(4, dtype=bool)
            mask[done] = True
            np.testing.assert_array_equal(infos["_final_obs"], mask)
            np.testing.assert_array_equal(np.stack(infos["final_obs"][done]), s_info.final_obs.numpy())
            assert all(o is None for o in infos["final_obs"][~mask])
            np.testing.assert_array_equal(infos["final_info"]["map_index"][done], before[done].numpy())
            np.testing.assert_array_equal(infos["final_info"]["_collisions"], mask)
    assert finished >= 8


def test_vector_env_episode_statistics(setting):
    data, _, maps = setting
    envs = gymnasium.wrappers.vector.RecordEpisodeStatistics(
        SwarmNavVectorEnv(num_envs=3, maps=maps, size=data.size, num_particles=3, max_steps=13))
    envs.reset(seed=0)
    returns = np.zeros(3)
    for _ in range(13):  # zero action (+x) never delivers everything: every episode is cut at 13 steps
        _, rewards, terminated, truncated, infos = envs.step(np.zeros(3, dtype=np.int64))
        returns += rewards
    assert truncated.all() and not terminated.any()
    np.testing.assert_array_equal(infos["episode"]["l"], [13, 13, 13])
    np.testing.assert_allclose(infos["episode"]["r"], returns, rtol=1e-6)


def test_vector_env_render_and_bad_actions(setting):
    data, _, maps = setting
    envs = SwarmNavVectorEnv(num_envs=2, render_mode="rgb_array", maps=maps, size=data.size, num_particles=3)
    envs.reset(seed=0)
    frames = envs.render()
    assert len(frames) == 2 and all(f.dtype == np.uint8 and f.shape[2] == 3 for f in frames)
    for bad in ([0], [0, 12], [0.0, 1.0], [-1, 0]):
        with pytest.raises(ValueError, match=r"actions must be 2 integers in \[0, 12\)"):
            envs.step(np.array(bad))


def test_keyword_errors(tmp_path, setting):
    data, env_cfg, maps = setting
    with pytest.raises(ConfigError, match=r"unknown keyword argument 'num_particle'; allowed: data keys size, "
                                          r".*env keys num_particles, .*maps, device, render_mode"):
        gymnasium.make(ENV_ID, num_particle=3)
    with pytest.raises(ConfigError, match="env.num_particles: Value 'many'"):
        gymnasium.make(ENV_ID, num_particles="many")
    with pytest.raises(ConfigError, match=r"data.size is given twice \(size and data_size\)"):
        gymnasium.make(ENV_ID, size=[6, 6, 6], data_size=[6, 6, 6])
    with pytest.raises(ConfigError, match="env.num_particles=28 exceeds the 27 cells"):  # config.validate
        gymnasium.make(ENV_ID, num_particles=28, num_maps=2)
    with pytest.raises(ConfigError, match="unknown keyword argument 'out'"):
        gymnasium.make(ENV_ID, out="x.npz")
    path = dataset.save(maps, tmp_path / "maps.npz")
    with pytest.raises(dataset.DatasetError, match=r"maps are \[6, 6, 5\] but data.size=\[10, 10, 10\]"):
        gymnasium.make(ENV_ID, data_path=str(path))
    env = gymnasium.make(ENV_ID, data_path=str(path), data_size=[6, 6, 5], env_num_particles=3)
    np.testing.assert_array_equal(env.unwrapped.maps.obstacles, maps.obstacles)
    with pytest.raises(ConfigError, match="give maps or data_path, not both"):
        gymnasium.make(ENV_ID, maps=maps, data_path=str(path), size=[6, 6, 5])


def test_gym_doc_runs(tmp_path, monkeypatch, capsys):
    code = "\n".join(re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "gym.md").read_text(), re.S))
    assert "TIMESTEPS = 512" in code
    monkeypatch.chdir(tmp_path)
    threads = torch.get_num_threads()
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=f".*{SB3_SHAPE_WARNING}")
            exec(compile(code.replace("TIMESTEPS = 512", "TIMESTEPS = 128"), "docs/gym.md", "exec"),
                 {"__name__": "docs_gym"})
    finally:
        torch.set_num_threads(threads)  # the doc sets one thread
    out = capsys.readouterr().out
    assert "SB3 PPO after 128 steps" in out and "episodes; collisions" in out
    assert (tmp_path / "swarm.png").is_file()


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available here")
def test_cuda_without_cuda_is_a_config_error():
    for make in (lambda: gymnasium.make(ENV_ID, device="cuda"), lambda: gymnasium.make_vec(ENV_ID, 2, device="cuda")):
        with pytest.raises(ConfigError, match="device='cuda' but CUDA is not available here; use device=cpu"):
            make()
