"""The benchmarks run and print well-formed JSON. Their speeds are read by people, not asserted; what is
checked is what must hold whatever the speed: FLOP counts by hand, the profile adding up, bad input."""

import json

import pytest
import torch

from swarm_ppo import bench
from swarm_ppo.config import ModelConfig
from swarm_ppo.model import ActorCritic
from swarm_ppo.sections import Sections, exclusive


def test_bench_env_json(capsys, tmp_path):
    bench.main(["env", "--batch-sizes", "4", "--steps", "2", "--repeats", "1", "--maps", "3",
                "--out", str(tmp_path / "env.json")])
    result = json.loads(capsys.readouterr().out)
    assert result == json.loads((tmp_path / "env.json").read_text())
    rates = [r for r in result["results"] if "env_steps_per_s" in r]
    assert {r["map"] for r in rates} == {"10^3", "20^3"} and all(r["env_steps_per_s"] > 0 for r in rates)
    assert all(p["astar_ms_per_map"] > 0 and p["scipy_dijkstra_ms_per_map"] > 0 for p in result["pathfinding"])


def test_bench_train_json_with_profile(capsys):
    bench.main(["train", "--experiments", "exp1", "--iterations", "1", "--repeats", "1", "--profile",
                "--variants", "fp32", "bf16+state"])
    result = json.loads(capsys.readouterr().out)
    rows = result["results"]
    assert [(r["experiment"], r["variant"]) for r in rows] == [("exp1", "fp32"), ("exp1", "bf16+state")]
    assert rows[1]["overrides"] == ["model.precision=bf16", "ppo.rollout_storage=state"]
    for r in rows:
        assert r["train_env_steps_per_s"] > 0 and r["network_share_of_update"] > 0
        own = r["profile_own_share"]
        # every part of an iteration is inside some section, and the own times partition it
        assert abs(sum(own.values()) - 1) < 0.02 and min(own.values()) >= 0
        assert {"rollout/env_step/render", "rollout/forward", "update/gae", "update/backward", "update/optimizer",
                "logging"} <= own.keys()
        precision = "bf16" if "bf16" in r["variant"] else "fp32"
        assert r["matmul_peak_gflops"] == result["matmul_peak_gflops"][precision]
    assert "update/observations/render" in rows[1]["profile_own_share"]  # state storage renders per minibatch
    assert "update/observations/render" not in rows[0]["profile_own_share"]


def test_flop_count_matches_the_hand_count():
    net = ActorCritic(ModelConfig(), 1, (10, 10, 10), 12)
    # 2 FLOPs per multiply-add: conv 1->4 on 8^3 outputs, conv 4->8 on 6^3, fc 1728->32, heads 32->16->{12,1}
    forward = 2 * (8**3 * 4 * 27 + 6**3 * 8 * 4 * 27 + 8 * 6**3 * 32 + 2 * 32 * 16 + 16 * 12 + 16)
    # backward: weight gradients of every layer, input gradients of every layer but the first
    backward = 2 * forward - 2 * 8**3 * 4 * 27
    flops = bench.training_flops(net, torch.zeros(3, 1, 10, 10, 10, dtype=torch.uint8), epochs=4, rollout_steps=64)
    assert flops["forward_flops_per_sample"] == forward
    assert flops["forward_backward_flops_per_sample"] == forward + backward
    assert flops["train_flops_per_env_step"] == round(forward * (1 + 1 / 64) + 4 * (forward + backward))


def test_sections_nest_and_partition_time():
    sections = Sections(enabled=True)
    with sections("outer"):
        with sections("inner"):
            sum(range(10000))
        sections.wrap("leaf", sum)(range(10000))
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
    from swarm_ppo.train import train
    from tests.test_train import SMOKE, compose_config

    bench.main(["memory", "--experiment", "exp1", "--variants", "state", "--episodes", "16"])
    (row,) = json.loads(capsys.readouterr().out)["results"]
    assert row["variant"] == "state" and row["num_envs"] == 64 and 50 < row["peak_rss_mib"] < 24 * 1024
    train(compose_config("experiment=exp1", *SMOKE, "logger.tensorboard=false"), tmp_path)
    bench.main(["eval", "--checkpoint", str(tmp_path), "--episodes", "6", "--num-envs", "4", "--repeats", "1",
                "--variants", "fp32", "bf16+channels_last"])
    rows = json.loads(capsys.readouterr().out)["results"]
    assert [r["variant"] for r in rows] == ["fp32", "bf16+channels_last"]
    for r in rows:
        assert r["episodes"] == 6 and r["episodes_per_s"] > 0 and 1 <= r["mean_episode_steps"] <= 50


@pytest.mark.parametrize("argv, needle", [
    (["train", "--variants", "bf16+fast"], "unknown lever 'fast'"),
    (["train", "--iterations", "0"], "must be >= 1"),
    (["eval", "--checkpoint", "/nonexistent/run"], "/nonexistent/run"),
    (["memory", "--experiment", "exp1", "--episodes", "1", "--device", "tpu"], "device='tpu' is not allowed"),
])
def test_bench_bad_input_is_one_line(argv, needle, capsys):
    with pytest.raises(SystemExit) as exit_info:
        bench.main(argv)
    assert exit_info.value.code != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert needle in err[-1]
