"""Evaluation: held-out maps, one episode per map against the reference env, the CLI (the intervals: test_stats.py)."""

import dataclasses
import json
import subprocess
import sys

import pytest
import torch

from swarm_ppo.core.config import Config, DataConfig, EvalConfig, validate
from swarm_ppo.core.moves import MOVES
from swarm_ppo.env.reference import ReferenceSwarmEnv
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.evaluation.evaluate import held_out_maps, run_episodes, summarize_episodes, with_start_sets
from swarm_ppo.learn.train import train
from swarm_ppo.maps.dataset import training_maps
from tests.test_train import SMOKE, compose_config

EVALUATE = [sys.executable, "-m", "swarm_ppo.evaluate", "experiment=exp1"]


def test_held_out_maps_differ_from_training_maps():
    config = Config(data=DataConfig(num_maps=200), eval=EvalConfig(num_maps=200))
    train_maps, test_maps = training_maps(config), held_out_maps(config, [2])
    train_set = {m.tobytes() for m in train_maps.obstacles}
    shared = sum(m.tobytes() in train_set for m in test_maps.obstacles)
    assert shared <= 2  # only a chance collision of near-empty maps could repeat one


def test_one_episode_per_map_against_the_reference_env():
    config = Config(data=DataConfig(num_maps=10), eval=EvalConfig(num_maps=37))
    maps = with_start_sets(held_out_maps(config, [3]), config.env, 3, seed=5)
    env_cfg = dataclasses.replace(config.env, num_particles=3, starts="dataset")
    env = SwarmEnv(env_cfg, maps, num_envs=8)
    # A fixed action cycle, replayed on the reference env map by map as an independent check.
    cycle = torch.tensor([6, 8, 10, 0, 2, 4, 1])

    def controller(env, obs):
        return cycle[env.steps % len(cycle)]

    records = run_episodes(env, controller, maps.num_maps)
    assert sorted(records["map_index"]) == list(range(37))
    for i in range(maps.num_maps):
        ref = ReferenceSwarmEnv(maps.obstacles[i], maps.paths[i, : maps.path_lengths[i]], MOVES["paper12"],
                                env.max_steps, "pass")
        ref.reset(maps.starts[i])
        total, collisions, steps, done = 0.0, 0, 0, False
        while not done:
            _, r, term, trunc, terms = ref.step(int(cycle[steps % len(cycle)]))
            total, collisions, steps, done = total + r, collisions + terms[2], steps + 1, term or trunc
        k = list(records["map_index"]).index(i)
        assert records["reached_all"][k] == term and records["collisions"][k] == collisions
        assert records["steps"][k] == steps and records["return"][k] == pytest.approx(total, rel=1e-5)
    s = summarize_episodes(records)
    assert s["episodes"] == 37 and 0 <= s["reached_all_rate"]["mean"] <= 1


def test_evaluate_cli_with_a_checkpoint(tmp_path):
    train(compose_config("experiment=exp1", *SMOKE), tmp_path / "run")
    out = tmp_path / "eval.json"
    r = subprocess.run([*EVALUATE, f"eval.checkpoint={tmp_path}/run", "eval.num_maps=12", "eval.particles=[2,5]",
                        "env.start_box=3", f"eval.out={out}", f"hydra.run.dir={tmp_path}/h"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    result = json.loads(out.read_text())
    assert [row["num_particles"] for row in result["rows"]] == [2, 5]
    assert all(row["summary"]["episodes"] == 12 for row in result["rows"])
    assert "reached-all" in r.stdout
    bad = subprocess.run([*EVALUATE, f"eval.checkpoint={tmp_path}/run", "model=doubled", f"hydra.run.dir={tmp_path}/2"],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "model.feature_dim: checkpoint 32 vs run 64" in bad.stderr
    for override, needle in [("eval.controller=magic", "eval.controller"), ("eval.data_seed=0", "held out"),
                             ("eval.particles=[99]", "eval.particles")]:
        bad = subprocess.run([*EVALUATE, override],
                             capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert bad.returncode == 2 and needle in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_oracle_evaluation_records_where_each_search_finished(tmp_path):
    """eval.controller=oracle: each episode's `oracle_optimal` is whether `solve` finishes within eval.oracle_budget
    on that map and start set, checked by solving each again (5 environments for 12 maps, so most episodes run on
    an environment that ran another map before). The budget is set between the searches' sizes on
    these maps, so that some finish and some do not; a budget of 1 state finishes nowhere."""
    from swarm_ppo.evaluation.evaluate import evaluate
    from swarm_ppo.planning.oracle import solve

    base = ["experiment=exp3_p5_10", "eval.controller=oracle", "eval.num_maps=12", "eval.num_envs=5",  # reused envs
            f"eval.out={tmp_path}/e.json"]
    config = validate(compose_config(*base))
    maps = held_out_maps(config, [config.env.num_particles])
    starts = with_start_sets(maps, config.env, config.env.num_particles, config.eval.data_seed).starts
    moves = MOVES[config.env.moves]

    def searches(budget):
        return [solve(maps.obstacles[i], starts[i], moves, "pass", config.env.max_steps, budget) for i in range(12)]
    sizes = sorted(r.expanded for r in searches(200_000))
    assert sizes[0] < sizes[-1]
    for budget in (1, sizes[6]):
        result = evaluate(compose_config(*base, f"eval.oracle_budget={budget}"), tmp_path)
        assert result["eval"]["oracle_budget"] == budget  # the JSON says which budget its rows had
        row = result["rows"][0]
        fresh = searches(budget)
        expected = [float(r.optimal) for r in fresh]
        assert row["episodes"]["oracle_optimal"] == expected, budget
        assert row["episodes"]["oracle_expanded"] == [float(r.expanded) for r in fresh]
        assert row["episodes"]["oracle_planned"] == [float(r.delivered) for r in fresh]
        assert row["summary"]["oracle_optimal_rate"]["mean"] == sum(expected) / 12
        assert (0 < sum(expected) < 12) if budget > 1 else not any(expected)
