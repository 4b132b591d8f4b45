"""compute.particle_windows (swarm_ppo/windows.py) against the dense network it replaces: the same logits, values
and parameter gradients on hand-built observations with particles at the borders, in corners, on t, stacked in
one voxel, in overlapping windows and all delivered; on a trained checkpoint; and the same training metrics.

Tolerances: the windowed path feeds the same layers the same inputs, but oneDNN sums a convolution's weight
gradient over other blocks of voxels in another order, so the weight gradients differ by fp32 rounding (measured
<= 1e-5 relative); logits and values agree to 1e-6 (the forward sums are the same, the output is ~1e-2)."""

import dataclasses

import pytest
import torch

from swarm_ppo.core.config import ComputeConfig, ConfigError, ModelConfig, validate
from swarm_ppo.learn import checkpoint, windows
from swarm_ppo.learn.model import ActorCritic
from tests.learning import compose_config, read_metrics
from tests.test_train import SMOKE


def paper_obs(obstacles: torch.Tensor, positions: torch.Tensor, mode: str) -> torch.Tensor:
    """Observations by the paper's definition (§3.2), written out here independently of the env:
    obstacles (B, X, Y, Z) 0/1, positions (B, P, 3). paper: obstacle 1 + 2 per particle, one channel;
    channels: obstacles, particle counts, and a third 0/1 channel (the optimal path; any fixed pattern here)."""
    b = len(obstacles)
    counts = torch.zeros_like(obstacles)
    for i in range(b):
        for x, y, z in positions[i].tolist():
            counts[i, x, y, z] += 1
    if mode == "paper":
        return (obstacles + 2 * counts)[:, None].to(torch.uint8)
    path = torch.zeros_like(obstacles)
    path[:, torch.arange(obstacles.shape[1]), 0, 0] = 1
    return torch.stack([obstacles, counts, path], 1).to(torch.uint8)


def hard_cases(size, num_particles, generator):
    """(B, P, 3) start sets that exercise every clamp and overlap of the windows."""
    hi = torch.tensor(size) - 1
    cases = [
        torch.zeros(num_particles, 3, dtype=torch.long),  # all stacked on (0, 0, 0)
        hi.expand(num_particles, 3).clone(),  # all delivered: stacked on t
        torch.stack([torch.zeros(3, dtype=torch.long), hi, torch.tensor([0, hi[1], 0])]
                    + [hi // 2] * (num_particles - 3)),  # corners and the middle
        torch.stack([hi // 2 + torch.tensor([i % 2, 2 * (i % 2), 0]) for i in range(num_particles)]),  # overlapping
        torch.stack([torch.tensor([hi[0], i % (hi[1] + 1), 0]) for i in range(num_particles)]),  # on a border face
    ]
    random = [torch.stack([torch.randint(0, int(s), (num_particles,), generator=generator) for s in size], 1)
              for _ in range(11)]
    return torch.stack(cases + random)


def forward_backward(net, obs):
    net.zero_grad()
    logits, value = net(obs)
    (logits.square().sum() + (3 * value).sum()).backward()
    return logits.detach(), value.detach(), {n: p.grad.clone() for n, p in net.named_parameters()}


def assert_same_function(dense, windowed, obs):
    l0, v0, g0 = forward_backward(dense, obs)
    l1, v1, g1 = forward_backward(windowed, obs)
    torch.testing.assert_close(l1, l0, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(v1, v0, rtol=1e-5, atol=1e-6)
    for name, grad in g0.items():
        scale = grad.abs().max().item()
        torch.testing.assert_close(g1[name], grad, rtol=1e-4, atol=1e-5 * scale + 1e-12, msg=name)


def pair(size, channels, mode, **model):
    torch.manual_seed(0)
    cfg = ModelConfig(**model)
    dense = ActorCritic(cfg, channels, size, 12, obs_mode=mode)
    windowed = ActorCritic(cfg, channels, size, 12, obs_mode=mode, compute=ComputeConfig(particle_windows=True))
    windowed.load_state_dict(dense.state_dict())
    assert windowed.particle_windows
    return dense, windowed


@pytest.fixture
def always_windows(monkeypatch):
    """The windowed path even where the dense stack would read fewer voxels (small maps, few samples)."""
    monkeypatch.setattr(windows, "pays", lambda *args: True)
    monkeypatch.setattr(windows, "applies", lambda size, kernel_size: min(size) >= 9)


@pytest.mark.parametrize("mode", ["paper", "channels"])
@pytest.mark.parametrize("size", [(20, 20, 20), (20, 14, 17), (12, 9, 15), (10, 10, 10)])
def test_windows_give_the_dense_logits_values_and_gradients(mode, size, always_windows):
    g = torch.Generator().manual_seed(1)
    positions = hard_cases(size, 4, g)  # (16, 4, 3)
    maps = (torch.rand(4, *size, generator=g) < 0.15).long()
    obstacles = maps[torch.arange(len(positions)) % 3]  # 16 samples of 3 maps; the 4th map is unused
    obstacles[-1] = maps[3]  # ... but for one sample
    dense, windowed = pair(size, 3 if mode == "channels" else 1, mode, feature_dim=64, head_dim=32)
    seen = []
    windowed.features[0].register_forward_hook(lambda module, args, out: seen.append(tuple(args[0].shape)))
    assert_same_function(dense, windowed, paper_obs(obstacles, positions, mode))
    # the windows really ran: the conv stack saw the 4 distinct maps, then 9^3 windows around particle voxels and,
    # where the valid output has room, larger windows around clustered particles
    assert seen[0][0] == 4 and seen[0][2:] == size and seen[1][2:] == (9, 9, 9)
    # (the clustered case spans 2 voxels: its window of side 9 + 2 needs an output extent min(size) - 4 >= 7)
    assert len(seen) == (3 if min(size) >= 11 else 2) and (len(seen) == 2 or seen[2][2] > 9)


def test_windows_give_the_dense_network_in_bf16_and_channels_last(always_windows):
    size = (20, 20, 20)
    g = torch.Generator().manual_seed(2)
    positions = hard_cases(size, 3, g)
    obstacles = (torch.rand(2, *size, generator=g) < 0.1).long()[torch.arange(len(positions)) % 2]
    obs = paper_obs(obstacles, positions, "paper")
    torch.manual_seed(0)
    for compute in (dict(precision="bf16"), dict(channels_last=True)):
        dense = ActorCritic(ModelConfig(), 1, size, 12, compute=ComputeConfig(**compute))
        windowed = ActorCritic(ModelConfig(), 1, size, 12, compute=ComputeConfig(**compute, particle_windows=True))
        windowed.load_state_dict(dense.state_dict())
        (l0, v0), (l1, v1) = dense(obs), windowed(obs)  # with gradients on: the windowed path
        # bf16: both round to 8 bits of mantissa, at the same points, so they agree far better than bf16 vs fp32
        tol = 2e-2 if compute.get("precision") == "bf16" else 1e-6
        torch.testing.assert_close(l1, l0, rtol=tol, atol=tol)
        torch.testing.assert_close(v1, v0, rtol=tol, atol=tol)


def test_the_kept_buffers_carry_nothing_from_one_minibatch_to_the_next(always_windows):
    """The windowed Linear writes its input and its gradient into buffers the model keeps (windows.Workspace): a
    minibatch after another gives the dense network's function as a first one does; and a kept input overwritten by
    a second forward before the first one's backward ran fails autograd's version check, not silently."""
    size = (20, 20, 20)
    g = torch.Generator().manual_seed(3)
    first, second = ((torch.rand(3, *size, generator=g) < 0.12).long()[torch.arange(16) % 3] for _ in range(2))
    obs_first = paper_obs(first, hard_cases(size, 3, g), "paper")
    obs_second = paper_obs(second, hard_cases(size, 3, g), "paper")
    dense, windowed = pair(size, 1, "paper", feature_dim=64, head_dim=32)
    forward_backward(windowed, obs_first)  # fills the kept buffers
    assert_same_function(dense, windowed, obs_second)
    windowed.zero_grad()
    pending = windowed(obs_first)[0].square().sum()
    windowed(obs_first)  # the same entries again: overwrites the kept input `pending` still needs
    with pytest.raises(RuntimeError, match="modified by an inplace operation"):
        pending.backward()


def test_windows_give_the_dense_bf16_gradients(always_windows):
    """bf16 autocast through the windowed Linear's own backward: the weight gradients of dense and windowed bf16
    agree to bf16 rounding: 8 bits of mantissa, and the windowed features sum two bf16 products where the dense
    network rounds one, so 6e-2 of each gradient's scale (measured: at most 3.1e-2, the critic's first layer)."""
    size = (20, 20, 20)
    g = torch.Generator().manual_seed(4)
    obstacles = (torch.rand(2, *size, generator=g) < 0.1).long()[torch.arange(16) % 2]
    obs = paper_obs(obstacles, hard_cases(size, 3, g), "paper")
    torch.manual_seed(0)
    dense = ActorCritic(ModelConfig(feature_dim=64, head_dim=32), 1, size, 12, compute=ComputeConfig(precision="bf16"))
    windowed = ActorCritic(ModelConfig(feature_dim=64, head_dim=32), 1, size, 12,
                           compute=ComputeConfig(precision="bf16", particle_windows=True))
    windowed.load_state_dict(dense.state_dict())
    _, _, g0 = forward_backward(dense, obs)
    _, _, g1 = forward_backward(windowed, obs)
    for name, grad in g0.items():
        assert g1[name].dtype == grad.dtype == torch.float32, name
        scale = grad.abs().max().item()
        torch.testing.assert_close(g1[name], grad, rtol=0, atol=6e-2 * scale + 1e-12, msg=name)


def test_distinct_rows_groups_exactly_the_equal_maps():
    g = torch.Generator().manual_seed(5)
    maps = (torch.rand(6, 1, 9, 10, 11, generator=g) < 0.3).to(torch.uint8)  # 990 voxels: padded to 124 words
    maps[5] = maps[4]
    maps[5, 0, 8, 9, 10] ^= 1  # differs from map 4 in the last voxel only
    picks = torch.randint(0, 6, (40,), generator=g)
    first, group = windows.distinct_rows(windows.map_words(maps[picks]))
    same = picks[:, None] == picks[None, :]
    assert torch.equal(group[:, None] == group[None, :], same)
    assert torch.equal(picks[first[group]], picks) and len(first) == len(set(picks.tolist()))


def test_the_dense_stack_runs_where_it_reads_fewer_voxels():
    # 10^3 maps, 64 samples of 64 maps with 10 particles: windows would read 64*1000 + 640*729 voxels, dense 64*1000
    assert not windows.pays(64, 64, 640 * 729, (10, 10, 10))
    # a PPO minibatch at 20^3: 1024 samples of ~100 maps, 3 particles each
    assert windows.pays(1024, 100, 3072 * 729, (20, 20, 20))


def test_clustered_particles_share_one_window():
    # sample 0: 3 voxels within 2 per axis -> one 11^3 window (1331 < 3 * 729); sample 1: two far apart; sample 2:
    # one voxel; sample 3: none
    cells = torch.tensor([[0, 5, 5, 5], [0, 6, 7, 5], [0, 7, 5, 6], [1, 0, 0, 0], [1, 19, 19, 19], [2, 3, 3, 3]])
    merged, extra, voxels, low = windows.plan(cells, 4, [16, 16, 16], 3)
    assert merged.tolist() == [True, False, False, False] and extra == 2
    assert voxels == 11**3 + 3 * 9**3 and low[0].tolist() == [5, 5, 5]


def test_forwards_without_gradients_run_densely():
    """Rollout and evaluation forwards hold each map once: they take the dense stack (the same function)."""
    dense, windowed = pair((20, 20, 20), 1, "paper")
    seen = []
    windowed.features[0].register_forward_hook(lambda module, args, out: seen.append(tuple(args[0].shape)))
    obs = paper_obs((torch.rand(8, 20, 20, 20) < 0.1).long(), torch.randint(0, 20, (8, 3, 3)), "paper")
    with torch.no_grad():
        torch.testing.assert_close(windowed(obs), dense(obs), rtol=0, atol=0)
    assert seen == [(8, 1, 20, 20, 20)]


def test_maps_too_small_for_a_window_run_densely():
    assert windows.applies((20, 20, 20), 3) and windows.applies((16, 16, 12), 3)
    assert not windows.applies((8, 30, 30), 3) and not windows.applies((10, 10, 10), 3)  # too thin; window 73%
    for size in ((8, 10, 10), (10, 10, 10)):
        net = ActorCritic(ModelConfig(), 1, size, 12, compute=ComputeConfig(particle_windows=True))
        assert not net.particle_windows


def test_windows_refuse_ego_observations():
    with pytest.raises(ConfigError, match=r"^compute.particle_windows=true needs env.obs=paper or channels"):
        validate(compose_config("experiment=nav1", "compute.particle_windows=true"))


def test_a_short_training_run_gives_the_same_metrics_and_checkpoint_function(tmp_path):
    """20^3, exp2's network: the trained weights of a smoke run with windows equal the dense run's to rounding,
    its logged metrics agree, and the trained network (a real checkpoint) computes the dense function on the
    env's own observations."""
    from swarm_ppo.env.swarm import SwarmEnv
    from swarm_ppo.learn.train import train
    from swarm_ppo.maps.dataset import training_maps

    common = ["experiment=exp2", *SMOKE, "logger.tensorboard=false"]
    for flag in ("false", "true"):
        train(compose_config(*common, f"compute.particle_windows={flag}"), tmp_path / flag)
    dense_metrics, window_metrics = read_metrics(tmp_path / "false"), read_metrics(tmp_path / "true")
    assert len(dense_metrics) == len(window_metrics) >= 2
    for a, b in zip(dense_metrics, window_metrics, strict=True):
        assert a.keys() == b.keys()
        for key, value in a.items():
            if isinstance(value, float):
                assert b[key] == pytest.approx(value, rel=1e-3, abs=1e-5), key
            else:
                assert b[key] == value, key
    states = [checkpoint.load(tmp_path / flag)["model"] for flag in ("false", "true")]
    for name, weight in states[0].items():
        torch.testing.assert_close(states[1][name], weight, rtol=1e-4, atol=1e-6)

    config = validate(compose_config(*common))
    env = SwarmEnv(config.env, training_maps(config), num_envs=32, seed=3)
    obs = env.reset()
    for _ in range(6):  # a few steps in, some particles stacked and some delivered
        obs = env.step(torch.randint(0, env.num_actions, (32,)))[0]
    as_dict = dataclasses.asdict(config)
    dense = checkpoint.load_policy(tmp_path / "false", as_dict)
    windowed = checkpoint.load_policy(tmp_path / "false", {**as_dict, "compute": {"particle_windows": True}})
    assert windowed.particle_windows and not dense.particle_windows
    dense.train(), windowed.train()
    assert_same_function(dense, windowed, obs)
