"""The batched environment against hand-computed traces and a plain per-environment reference."""

import dataclasses
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_ppo.core.config import ConfigError, EnvConfig
from swarm_ppo.core.moves import MOVES
from swarm_ppo.env.reference import ReferenceSwarmEnv
from swarm_ppo.env.swarm import SwarmEnv
from tests.conftest import make_mapset

# paper12 action indices used in the traces
PX, PYZ, PXZ, PXY = 0, 10, 8, 6


def hand_map():
    obstacles = np.zeros((1, 4, 4, 4), dtype=bool)
    obstacles[0, 1, 0, 0] = obstacles[0, 1, 1, 1] = True
    path = [(0, 0, 0), (1, 0, 0), (2, 0, 0), (3, 0, 0), (3, 1, 1), (3, 2, 2), (3, 3, 3)]
    return make_mapset(obstacles, [path], [[(0, 0, 0), (0, 1, 0)]])


def run_trace(mode, actions, max_steps=None, delivered_reward="every_step"):
    cfg = EnvConfig(num_particles=2, start_box=1, obstacles=mode, starts="dataset", max_steps=max_steps,
                    delivered_reward=delivered_reward)
    env = SwarmEnv(cfg, hand_map(), num_envs=1)
    env.reset()
    out = []
    for a in actions:
        pos_before = env.positions.clone()
        obs, r, term, trunc, info = env.step(torch.tensor([a]))
        out.append(dict(reward=r.item(), term=term.item(), trunc=trunc.item(), target=info.target.item(),
                        path=info.on_path.item(), coll=info.collisions.item(), dist=info.distance.item(),
                        final=info.final_obs[0] if len(info.done_index) else obs[0],
                        obs=obs, before=pos_before, after=env.positions.clone()))
    return out


def expected_reward(a, b, c, d):
    return 100 * a + 20 * b - 5 * c - 5 * d


def test_pass_mode_trace():
    s = run_trace("pass", [PX, PYZ, PXZ, PXY, PYZ])
    # (a, b, c, d) per step, worked out by hand for particles starting at (0,0,0) and (0,1,0)
    hand = [(0, 1, 1, math.sqrt(22) + math.sqrt(17)),
            (0, 0, 1, math.sqrt(12) + 3),
            (0, 0, 0, math.sqrt(6) + math.sqrt(3)),
            (0, 1, 0, math.sqrt(2) + 1),
            (2, 2, 0, 0.0)]
    for step, (a, b, c, d) in zip(s, hand, strict=True):
        assert (step["target"], step["path"], step["coll"]) == (a, b, c)
        assert step["dist"] == pytest.approx(d, abs=1e-5)
        assert step["reward"] == pytest.approx(expected_reward(a, b, c, d), abs=1e-4)
    assert s[0]["final"][0, 1, 0, 0] == 1 + 2  # particle standing inside the obstacle voxel
    assert [x["term"] for x in s] == [False] * 4 + [True]
    assert not any(x["trunc"] for x in s)
    # after termination the env reset onto the (only) map's start set; final_obs shows both on t
    assert s[-1]["final"][0, 3, 3, 3] == 4
    assert s[-1]["after"].tolist() == [[[0, 0, 0], [0, 1, 0]]]


def test_block_mode_trace():
    s = run_trace("block", [PX, PYZ, PXZ, PXY, PYZ, PX])
    hand = [(0, 1, 1, math.sqrt(27) + math.sqrt(17)),
            (0, 0, 0, math.sqrt(17) + 3),
            (0, 0, 0, 3 + math.sqrt(3)),
            (0, 0, 0, math.sqrt(3) + 1),
            (1, 1, 0, 1.0),
            (2, 2, 0, 0.0)]
    for step, (a, b, c, d) in zip(s, hand, strict=True):
        assert (step["target"], step["path"], step["coll"]) == (a, b, c)
        assert step["reward"] == pytest.approx(expected_reward(a, b, c, d), abs=1e-4)
    assert s[0]["after"].tolist() == [[[0, 0, 0], [1, 1, 0]]]  # the blocked particle stayed put
    # step 6 moves +x: the delivered particle on t stays, the other one arrives
    assert s[5]["before"][0, 1].tolist() == [3, 3, 3]
    assert [x["term"] for x in s] == [False] * 5 + [True]


def test_delivered_reward_once():
    # The block trace again: particle B arrives at step 5, A at step 6. Paid once, B adds nothing at step 6.
    every = run_trace("block", [PX, PYZ, PXZ, PXY, PYZ, PX])
    once = run_trace("block", [PX, PYZ, PXZ, PXY, PYZ, PX], delivered_reward="once")
    assert [s["reward"] for s in once[:5]] == [s["reward"] for s in every[:5]]
    assert (once[5]["target"], once[5]["path"]) == (1, 1) and once[5]["reward"] == pytest.approx(120.0)
    assert every[5]["reward"] == pytest.approx(240.0)


def test_truncation_is_not_termination_and_resets():
    s = run_trace("pass", [PX, PYZ, PXZ], max_steps=2)
    assert [(x["term"], x["trunc"]) for x in s] == [(False, False), (False, True), (False, False)]
    # after truncation at step 2 the positions restarted from the start set
    assert s[1]["after"].tolist() == [[[0, 0, 0], [0, 1, 0]]]
    assert s[1]["final"][0, 1, 1, 1] == 1 + 2  # final obs kept the pre-reset state
    assert s[1]["obs"][0, 0, 0, 0, 0] == 2  # the returned obs is the new episode's


def test_delivered_particle_is_static():
    obstacles = np.zeros((1, 3, 3, 3), dtype=bool)
    ms = make_mapset(obstacles, [[(0, 0, 0), (2, 2, 2)]], [[(0, 0, 0), (2, 2, 2)]])
    env = SwarmEnv(EnvConfig(num_particles=2, start_box=2, starts="dataset"), ms, num_envs=1)
    env.reset()
    assert env.delivered.tolist() == [[False, True]]
    env.step(torch.tensor([1]))  # -x: the delivered particle must not follow
    assert env.positions[0, 1].tolist() == [2, 2, 2]


def test_channels_observation():
    env = SwarmEnv(EnvConfig(num_particles=2, start_box=1, obs="channels", starts="dataset"), hand_map(), 1)
    obs = env.reset()
    assert obs.shape == (1, 3, 4, 4, 4) and obs.dtype == torch.uint8
    assert obs[0, 0].sum() == 2 and obs[0, 1].sum() == 2 and obs[0, 2].sum() == 7
    assert obs[0, 1, 0, 1, 0] == 1 and obs[0, 2, 3, 3, 3] == 1


def test_random_start_sets_follow_eq13():
    rng = np.random.default_rng(0)
    obstacles = rng.random((8, 6, 6, 6)) < 0.2
    obstacles[:, 0, 0, 0] = False
    obstacles[:, -1, -1, -1] = False
    ms = make_mapset(obstacles, [[(0, 0, 0)]] * 8, np.zeros((8, 4, 3)))
    env = SwarmEnv(EnvConfig(num_particles=4, start_box=2), ms, num_envs=64, seed=3)
    for _ in range(5):
        env.reset()
        pos = env.positions.numpy()
        assert (pos[:, 0] == 0).all()  # (0,0,0) always in S
        assert (pos <= 2).all() and (pos >= 0).all()
        for b in range(64):
            assert len({tuple(p) for p in pos[b]}) == 4  # distinct
            assert not obstacles[env.map_index[b], pos[b, :, 0], pos[b, :, 1], pos[b, :, 2]].any()


@st.composite
def scenarios(draw):
    shape = tuple(draw(st.integers(2, 6)) for _ in range(3))
    n_maps = draw(st.integers(1, 3))
    seed = draw(st.integers(0, 2**16))
    rng = np.random.default_rng(seed)
    obstacles = rng.random((n_maps, *shape)) < draw(st.floats(0.0, 0.5))
    obstacles[:, 0, 0, 0] = False
    obstacles[(slice(None), *[s - 1 for s in shape])] = False
    k = min(1, min(shape) - 1)
    p = draw(st.integers(1, 2))
    box = [(x, y, z) for x in range(k + 1) for y in range(k + 1) for z in range(k + 1)]
    starts, paths = [], []
    for i in range(n_maps):
        free = [c for c in box if not obstacles[i][c] and c != (0, 0, 0)]
        if len(free) < p - 1:
            obstacles[i, :2, :2, :2] = False
            free = [c for c in box if c != (0, 0, 0)]
        starts.append([(0, 0, 0)] + [free[j] for j in rng.permutation(len(free))[: p - 1]])
        paths.append([tuple(int(c) for c in rng.integers(0, shape)) for _ in range(rng.integers(1, 6))])
    cfg = EnvConfig(num_particles=p, start_box=k, starts="dataset", moves=draw(st.sampled_from(list(MOVES))),
                    obstacles=draw(st.sampled_from(["pass", "block"])), max_steps=draw(st.integers(1, 12)),
                    delivered_reward=draw(st.sampled_from(["every_step", "once"])))
    num_envs = draw(st.integers(1, 5))
    actions = rng.integers(0, len(MOVES[cfg.moves]), size=(draw(st.integers(1, 25)), num_envs))
    return make_mapset(obstacles, paths, starts), cfg, num_envs, actions


@settings(max_examples=60, deadline=None)
@given(scenarios())
def test_batched_step_equals_reference(scenario):
    ms, cfg, num_envs, actions = scenario
    env = SwarmEnv(cfg, ms, num_envs)
    obs = env.reset()
    refs = []
    for b in range(num_envs):
        i = int(env.map_index[b])
        ref = ReferenceSwarmEnv(ms.obstacles[i], ms.paths[i, : ms.path_lengths[i]], MOVES[cfg.moves],
                                env.max_steps, cfg.obstacles, delivered_reward=cfg.delivered_reward)
        np.testing.assert_array_equal(ref.reset(ms.starts[i]), obs[b, 0].numpy())
        refs.append(ref)
    hi = np.array(ms.size) - 1
    for row in actions:
        before = env.positions.clone()
        was_delivered = env.delivered.clone()
        obs, reward, term, trunc, info = env.step(torch.from_numpy(row))
        for b, ref in enumerate(refs):
            ref_obs, ref_r, ref_term, ref_trunc, terms = ref.step(int(row[b]))
            finished = (info.done_index == b).nonzero()
            last_obs = info.final_obs[finished[0, 0]] if len(finished) else obs[b]
            np.testing.assert_array_equal(last_obs[0].numpy(), ref_obs)
            assert reward[b].item() == pytest.approx(ref_r, abs=1e-3)
            assert (term[b].item(), trunc[b].item()) == (ref_term, ref_trunc)
            assert [info.target[b].item(), info.on_path[b].item(), info.collisions[b].item()] == list(terms[:3])
            if ref_term or ref_trunc:  # follow the env onto its next map, as a user loop would
                assert len(finished) == 1
                np.testing.assert_array_equal(info.final_positions[finished[0, 0]].numpy(), ref.positions)
                np.testing.assert_array_equal(info.final_delivered[finished[0, 0]].numpy(), ref.delivered)
                i = int(env.map_index[b])
                refs[b] = ReferenceSwarmEnv(ms.obstacles[i], ms.paths[i, : ms.path_lengths[i]],
                                            MOVES[cfg.moves], env.max_steps, cfg.obstacles,
                                            delivered_reward=cfg.delivered_reward)
                np.testing.assert_array_equal(refs[b].reset(ms.starts[i]), obs[b, 0].numpy())
        done = (term | trunc)[:, None, None]
        stayed = torch.where(done, before, env.positions)
        assert (env.positions >= 0).all() and (env.positions <= torch.from_numpy(hi)).all()
        assert torch.equal(stayed[was_delivered], before[was_delivered])  # delivered never move


@pytest.mark.parametrize("key, value", [("obstacles", "Pass"), ("delivered_reward", "onc"), ("starts", "datset"),
                                        ("obs", "paperr"), ("moves", "paper13"), ("num_particles", 0),
                                        ("reward_potential", float("nan")), ("ego_radius", 0), ("start_box", 4)])
def test_env_built_directly_checks_its_config(key, value):
    """A library user (or the Gymnasium adapter) building SwarmEnv gets the CLI's one-line error naming the
    key, never a silent fall-back to another mode."""
    cfg = EnvConfig(num_particles=2, start_box=1, starts="dataset")
    with pytest.raises(ConfigError, match=rf"^env\.{key}="):
        SwarmEnv(dataclasses.replace(cfg, **{key: value}), hand_map(), num_envs=1)


def test_dataset_start_sets_must_hold_the_swarm():
    """The hand map's start sets hold 2 particles; 3 would be broadcast onto one voxel."""
    with pytest.raises(ConfigError, match=r"env\.starts=dataset needs start sets of env\.num_particles=3"):
        SwarmEnv(EnvConfig(num_particles=3, start_box=1, starts="dataset"), hand_map(), num_envs=1)


def test_state_dict_resumes_the_env_exactly():
    """An env rebuilt from another's state_dict continues exactly as the original would, across episode
    resets, which draw from the start-set generator and the data-set cursor."""
    rng = np.random.default_rng(3)
    obstacles = rng.random((6, 5, 5, 5)) < 0.15
    obstacles[:, 0, 0, 0] = obstacles[:, -1, -1, -1] = False
    maps = make_mapset(obstacles, [[(0, 0, 0)]] * 6, [[(0, 0, 0)] * 2] * 6)
    cfg = EnvConfig(num_particles=2, start_box=2, max_steps=4)
    actions = torch.from_numpy(rng.integers(0, 12, size=(30, 3)))
    original = SwarmEnv(cfg, maps, num_envs=3, seed=5)
    original.reset()
    for a in actions[:7]:
        original.step(a)
    copy = SwarmEnv(cfg, maps, num_envs=3, seed=99)  # another seed: the generator state must come from the dict
    copy.load_state_dict(original.state_dict())
    resets = 0
    for a in actions[7:]:
        out_a, out_b = original.step(a), copy.step(a)
        for x, y in zip(out_a[:4], out_b[:4], strict=True):
            assert torch.equal(x, y)
        assert torch.equal(out_a[4].final_positions, out_b[4].final_positions)
        resets += len(out_a[4].done_index)
    assert resets >= 6  # the check covered fresh start sets
    with pytest.raises(ValueError, match="does not fit"):
        SwarmEnv(cfg, maps, num_envs=2).load_state_dict(original.state_dict())
