"""The SB3 comparison runs both trainers in a tiny setting: real rates, the same network size on both sides
(counted here from our model and SB3's expected heads), and enough SB3 rollout + train cycles."""

import argparse
import tempfile

import pytest
import torch

from swarm_ppo.bench import vs_sb3
from swarm_ppo.core.config import ModelConfig
from swarm_ppo.learn.model import ActorCritic

ITERATIONS = 1
OVERRIDES = ["ppo.num_envs=4", "ppo.rollout_steps=8", "data.num_maps=16"]


@pytest.fixture(scope="module")
def temp_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("tempdir")


@pytest.fixture(scope="module")
def result(temp_dir):
    parser = argparse.ArgumentParser()
    vs_sb3.add_arguments(parser)
    threads, system_temp = torch.get_num_threads(), tempfile.tempdir
    tempfile.tempdir = str(temp_dir)  # where SB3's default logger would make its folders
    try:  # the benchmark sets the process-wide thread count
        return vs_sb3.bench(parser.parse_args(
            ["--iterations", str(ITERATIONS), "--threads", "1", "--overrides", *OVERRIDES]))
    finally:
        torch.set_num_threads(threads)
        tempfile.tempdir = system_temp


def test_the_benchmark_leaves_no_log_folders_behind(result, temp_dir):
    assert list(temp_dir.glob("SB3-*")) == []  # (torch's own caches may live there too)


def test_rates_and_ratio(result):
    assert result["benchmark"] == "vs-sb3" and result["machine"]["torch_threads"] == 1
    (row,) = result["results"]
    assert (row["experiment"], row["num_envs"], row["rollout_steps"], row["minibatch_size"]) == ("exp1", 4, 8, 8)
    assert row["torch_threads"] == 1 and row["iterations_timed"] == ITERATIONS
    ours, sb3 = row["ours_env_steps_per_s"], row["sb3_env_steps_per_s"]
    assert ours > 0 and sb3 > 0
    # the rates are rounded to whole steps/s, the ratio to 3 decimals from the unrounded ones
    assert row["ratio"] == pytest.approx(ours / sb3, rel=2 / min(ours, sb3), abs=1e-3)


def test_sb3_ran_every_cycle(result):
    (row,) = result["results"]
    assert row["sb3_cycles_run"] >= ITERATIONS + 1 and row["sb3_rollouts_run"] >= ITERATIONS + 1
    assert row["sb3_rollout_s_per_iteration"] > 0 and row["sb3_train_s_per_iteration"] > 0


def test_same_network_size(result):
    (row,) = result["results"]
    cfg = ModelConfig()  # exp1: the paper network
    num_actions = 12  # paper12 moves
    ours = ActorCritic(cfg, 1, (10, 10, 10), num_actions)
    features = sum(w.numel() for w in ours.features.parameters())
    f, h = cfg.feature_dim, cfg.head_dim
    sb3_heads = 2 * (f * h + h) + (h * num_actions + num_actions) + (h + 1)  # pi/vf hidden, action, value
    assert row["ours_parameters"] == sum(w.numel() for w in ours.parameters()) == features + sb3_heads
    assert row["sb3_parameters"] == features + sb3_heads
