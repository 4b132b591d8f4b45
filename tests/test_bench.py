"""The benchmarks run and print well-formed JSON. Their speeds are read by people, not asserted; what is
checked is what must hold whatever the speed: FLOP counts by hand, the profile adding up, bad input."""

import dataclasses
import json

import pytest
import torch

from swarm_ppo.bench import env, train, variants
from swarm_ppo.bench.__main__ import main
from swarm_ppo.core.config import DataConfig, EnvConfig, ModelConfig
from swarm_ppo.core.sections import Sections, exclusive
from swarm_ppo.figures import viewer
from swarm_ppo.figures.plot import rollout_trajectory
from swarm_ppo.learn import precision
from swarm_ppo.learn.model import ActorCritic
from swarm_ppo.maps.dataset import generate


def test_bench_env_json(capsys, tmp_path):
    main(["env", "--batch-sizes", "4", "--steps", "2", "--repeats", "1", "--maps", "3",
                "--out", str(tmp_path / "env.json")])
    result = json.loads(capsys.readouterr().out)
    assert result == json.loads((tmp_path / "env.json").read_text())
    rates = [r for r in result["results"] if "env_steps_per_s" in r]
    assert {r["map"] for r in rates} == {"10^3", "20^3"} and all(r["env_steps_per_s"] > 0 for r in rates)
    assert all(p["astar_ms_per_map"] > 0 and p["scipy_dijkstra_ms_per_map"] > 0 for p in result["pathfinding"])


def test_bench_train_json_with_profile(capsys):
    # precision=auto: bf16 only where the CPU has it, so the test costs the same everywhere (emulated bf16 on an AVX2
    # CPU multiplies ~500x slower than fp32)
    main(["train", "--experiments", "exp1", "--iterations", "1", "--repeats", "1", "--profile",
          "--variants", "compute=paper", "compute.precision=auto compute.rollout_storage=state"])
    result = json.loads(capsys.readouterr().out)
    rows = result["results"]
    assert [(r["experiment"], r["variant"]) for r in rows] == [
        ("exp1", "compute=paper"), ("exp1", "compute.precision=auto compute.rollout_storage=state")]
    assert rows[1]["overrides"] == ["compute.precision=auto", "compute.rollout_storage=state"]
    assert [r["precision"] for r in rows] == ["fp32", precision.resolved("auto", "cpu")]
    assert set(result["matmul_peak_gflops"]) == {r["precision"] for r in rows}  # no probe of an unused precision
    for r in rows:
        assert r["train_env_steps_per_s"] > 0 and r["network_share_of_update"] > 0
        own = r["profile_own_share"]
        # every part of an iteration is inside some section, and the own times partition it
        assert abs(sum(own.values()) - 1) < 0.02 and min(own.values()) >= 0
        assert {"rollout/env_step/render", "rollout/forward", "update/gae", "update/backward", "update/optimizer",
                "logging"} <= own.keys()
        assert r["matmul_peak_gflops"] == result["matmul_peak_gflops"][r["precision"]]
    assert "update/observations/render" in rows[1]["profile_own_share"]  # state storage renders per minibatch
    assert "update/observations/render" not in rows[0]["profile_own_share"]


def test_flop_count_matches_the_hand_count():
    net = ActorCritic(ModelConfig(), 1, (10, 10, 10), 12)
    # 2 FLOPs per multiply-add: conv 1->4 on 8^3 outputs, conv 4->8 on 6^3, fc 1728->32, heads 32->16->{12,1}
    forward = 2 * (8**3 * 4 * 27 + 6**3 * 8 * 4 * 27 + 8 * 6**3 * 32 + 2 * 32 * 16 + 16 * 12 + 16)
    # backward: weight gradients of every layer, input gradients of every layer but the first
    backward = 2 * forward - 2 * 8**3 * 4 * 27
    flops = train.training_flops(net, torch.zeros(3, 1, 10, 10, 10, dtype=torch.uint8), epochs=4, rollout_steps=64)
    assert flops["forward_flops_per_sample"] == forward
    assert flops["forward_backward_flops_per_sample"] == forward + backward
    assert flops["train_flops_per_env_step"] == round(forward * (1 + 1 / 64) + 4 * (forward + backward))


def test_sections_nest_and_partition_time():
    sections = Sections(enabled=True)
    with sections("outer"):
        with sections("inner"):
            sum(range(10000))
        with sections("leaf"):
            sum(range(10000))
    totals = sections.reset()
    assert set(totals) == {"outer", "outer/inner", "outer/leaf"} and sections.reset() == {}
    own = exclusive(totals)
    assert own["outer"] == pytest.approx(totals["outer"] - totals["outer/inner"] - totals["outer/leaf"])
    assert sum(own.values()) == pytest.approx(totals["outer"])
    off = Sections()
    with off("outer"):
        pass
    assert off.reset() == {}


def test_bench_memory_and_eval(capsys, tmp_path):
    from swarm_ppo.learn.train import train as run_training
    from tests.test_train import SMOKE, compose_config

    main(["memory", "--experiment", "exp1", "--variants", "compute.rollout_storage=state", "--episodes", "16"])
    (row,) = json.loads(capsys.readouterr().out)["results"]
    assert row["variant"] == "compute.rollout_storage=state" and row["num_envs"] == 64
    assert 50 < row["peak_rss_mib"] < 24 * 1024
    run_training(compose_config("experiment=exp1", *SMOKE, "logger.tensorboard=false"), tmp_path)
    main(["eval", "--checkpoint", str(tmp_path), "--episodes", "6", "--num-envs", "4", "--repeats", "1",
          "--variants", "compute=paper", "compute.precision=bf16 compute.channels_last=true"])
    rows = json.loads(capsys.readouterr().out)["results"]
    assert [r["variant"] for r in rows] == ["compute=paper", "compute.precision=bf16 compute.channels_last=true"]
    for r in rows:
        assert r["episodes"] == 6 and r["episodes_per_s"] > 0 and 1 <= r["mean_episode_steps"] <= 50


def test_bench_decide_json(capsys):
    main(["decide", "--checkpoint", "experiments/models/nav1.pt", "--experiment", "nav1", "--sizes", "10", "14",
          "--generators", "blobs", "rooms", "--particles", "3", "--episodes", "2"])
    result = json.loads(capsys.readouterr().out)
    rows = result["results"]
    assert [(r["generator"], r["size"]) for r in rows] == [("blobs", 10), ("blobs", 14), ("rooms", 10), ("rooms", 14)]
    for r in rows:
        assert r["episodes"] == 2 and r["max_steps"] == 3 * r["size"] + 20  # env.max_steps=null: n + m + l + 20
        assert r["policy_ms_per_step"] > 0 and r["prepare_ms_per_map"] > 0 and r["oracle_s_per_episode"] > 0
        assert r["shielded_ms_per_step"] > 0 and r["compaction_s_per_episode"] > 0  # nav1 is pass mode
        assert r["all_rules_ms_per_step"] > 0
        assert 0 <= r["policy_delivered"] <= 2 and 1 <= r["policy_steps_median"] <= r["max_steps"]
        # in pass mode the corner push always delivers, so the exact search always finds a plan
        assert r["oracle_delivered"] == 2 and r["oracle_steps_median"] <= r["max_steps"]


@pytest.mark.parametrize("argv, needle", [
    (["decide", "--experiment", "exp1"], "needs an env.obs=ego policy"),
    (["train", "--variants", "compute.precision=bf16 compute.fast=true"], "unknown config key 'compute.fast'"),
    (["train", "--variants", "compute=fastest"], "choose one of fast, paper"),
    (["train", "--variants", "compute.precision=fp16"], "compute.precision='fp16' is not allowed; choose one of fp32"),
    (["train", "--iterations", "0"], "must be >= 1"),
    (["eval", "--checkpoint", "/nonexistent/run"], "/nonexistent/run"),
    (["memory", "--experiment", "exp1", "--episodes", "1", "--device", "tpu"], "device='tpu' is not allowed"),
    (["planner", "--landmarks", "-1"], "--landmarks >= 0"),
    (["viewer", "--loads", "0"], "--loads must be >= 1"),
])
def test_bench_bad_input_is_one_line(argv, needle, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert needle in err[-1]


def test_variants_are_the_compute_presets_overrides():
    """A variant composes exactly as the same overrides on the training command line: `compute=fast` is the
    preset's keys, and a variant of single keys spelling them out gives the same config."""
    fast = variants.compose("exp2", "compute=fast", [])
    spelled = variants.compose("exp2", "compute.precision=auto compute.inference_chunk=256 "
                                       "compute.microbatch_size=0 compute.rollout_storage=state "
                                       "compute.particle_windows=true", [])
    assert fast == spelled
    assert (fast.compute.precision, fast.compute.microbatch_size, fast.compute.rollout_storage,
            fast.compute.particle_windows) == ("auto", 0, "state", True)
    paper = variants.compose("exp2", variants.BASELINE, [])
    assert dataclasses.replace(paper, compute=fast.compute) == fast  # nothing but compute.* differs


def test_env_settings_are_the_experiments_data_and_env():
    """The 10^3 and 20^3 settings the env benchmark steps are exp1's and exp2's maps and swarm (paper §4.1-4.2)."""
    ten, twenty = (variants.compose(env.SETTINGS[name], variants.BASELINE, []) for name in ("10^3", "20^3"))
    assert (ten.data.size, ten.data.max_obstacles, ten.data.max_obstacle_size, ten.env.num_particles) == \
        ([10, 10, 10], 8, 3, 2)
    assert (twenty.data.size, twenty.data.max_obstacles, twenty.data.max_obstacle_size, twenty.env.num_particles) == \
        ([20, 20, 20], 15, 4, 3)


def test_bench_viewer_without_a_browser_says_how_to_get_one(capsys, monkeypatch, tmp_path):
    monkeypatch.delenv("SWARM_CHROMIUM", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))  # no chromium on it
    with pytest.raises(SystemExit) as exit_info:
        main(["viewer", "--size", "8", "--steps", "3", "--loads", "1"])
    assert exit_info.value.code == 2
    assert "no chromium on PATH" in capsys.readouterr().err.strip().splitlines()[-1]


@pytest.mark.browser
def test_bench_viewer_measures_the_page_the_viewer_writes(capsys, tmp_path, chromium):
    """`bench viewer` times loads of the same file the viewer writes for its seeded walk: its size is that file's;
    --double-resolution times the same page at plotly's default resolution beside it."""
    main(["viewer", "--size", "8", "--particles", "3", "--steps", "12", "--loads", "2", "--double-resolution"])
    result = json.loads(capsys.readouterr().out)
    env_cfg = EnvConfig(num_particles=3, max_steps=12)
    maps = generate(DataConfig(size=[8, 8, 8], generator="rooms"), env_cfg, seed=0, num_maps=1)
    walk = torch.Generator().manual_seed(0)  # the bench's walk, restated
    episode = rollout_trajectory(maps, lambda env, obs: torch.randint(0, env.num_actions, (1,), generator=walk), 0,
                                 env_cfg)
    path = viewer.viewer_page([("random walk", episode)], env_cfg).write(tmp_path / "episode.html")
    assert result["file_mb"] == round(path.stat().st_size / 1e6, 3) and result["steps"] == 12
    assert len(result["load_seconds"]) == 2 and all(s > 0 for s in result["load_seconds"])
    assert len(result["double_resolution"]["load_seconds"]) == 2 and "full_bundle" not in result
