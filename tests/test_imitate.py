"""Learning from the exact oracle (swarm_ppo/imitate.py): the labels are the oracle's actions, the fitted network
imitates them, and the written policy is one that evaluate reads."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from swarm_ppo.config import ConfigError, validate
from swarm_ppo.controllers import OracleController
from swarm_ppo.dataset import training_maps
from swarm_ppo.env import SwarmEnv
from swarm_ppo.evaluate import evaluate
from swarm_ppo.imitate import drive, imitate, oracle_labels_along_its_plans, oracle_labels_from_here
from swarm_ppo.oracle import solve
from tests.test_train import compose_config

TINY = ["experiment=nav1", "data.num_maps=30", "ppo.num_envs=8", "logger.progress=false"]


def test_labels_along_the_plans_replay_the_oracles_plans():
    config = validate(compose_config(*TINY))
    env = SwarmEnv(config.env, training_maps(config), 8, seed=0)
    oracle = OracleController()
    labels, outcome = drive(env, oracle, 12, oracle_labels_along_its_plans(oracle), False, "")
    assert outcome["reached_all_rate"] == 1.0 and len(labels) > 12
    # independently: plan again from each labelled state; the label must be a first action of an optimal plan,
    # so one step of it leaves a state from which the remaining optimum is one step shorter at no more collisions
    moves = env.moves.numpy()
    for i in range(0, len(labels), 7):
        grid = env.maps.obstacles[int(labels.map_index[i])]
        left = env.max_steps - int(labels.steps[i])  # the plan the label came from had these steps left
        here = solve(grid, labels.positions[i].numpy(), moves, "pass", left)
        assert here.delivered and here.steps >= 1
        nxt, hit = env.successors(labels.positions[i][None], labels.map_index[i][None], env.moves[labels.action[i]])
        on_target = nxt[0].eq(env.upper).all(-1)
        active = ~labels.positions[i].eq(env.upper).all(-1)
        if bool((on_target | ~active).all()):
            assert here.steps == 1 and here.collisions == int((hit[0] & active).sum())
            continue
        after = solve(grid, torch.where(active[:, None], nxt[0], labels.positions[i]).numpy(), moves, "pass", left - 1)
        assert after.steps == here.steps - 1
        assert after.collisions + int((hit[0] & active).sum()) == here.collisions


def test_labels_from_here_are_the_first_actions_of_a_fresh_plan():
    config = validate(compose_config(*TINY))
    env = SwarmEnv(config.env, training_maps(config), 8, seed=1)
    env.reset()
    action = torch.zeros(8, dtype=torch.long)
    labels = oracle_labels_from_here(200_000)(env, action)
    for b in range(8):
        plan = solve(env.maps.obstacles[int(env.map_index[b])], env.positions[b].numpy(), env.moves.numpy(), "pass",
                     env.max_steps)
        assert int(labels[b]) == int(plan.actions[0])


def test_imitation_writes_a_policy_that_evaluate_reads(tmp_path):
    config = compose_config(*TINY, "imitate.episodes=40", "imitate.dagger_rounds=1", "imitate.dagger_episodes=16",
                            "imitate.epochs=3")
    result = imitate(config, tmp_path)
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rows] == [0, 1] and rows[1]["labels"] > rows[0]["labels"] > 40
    assert rows[0]["rollout_collision_free_rate"] == 1.0  # round 0's rollouts are the oracle's own
    assert all(0 <= r["accuracy"] <= 1 and np.isfinite(r["loss"]) for r in rows)
    assert result["rounds"] == rows
    evaluated = evaluate(compose_config("experiment=nav1", f"eval.checkpoint={tmp_path}/policy.pt", "eval.num_maps=8",
                                        f"eval.out={tmp_path}/eval.json", "logger.progress=false"), tmp_path)
    assert evaluated["rows"][0]["summary"]["episodes"] == 8


def test_fitting_learns_the_labels(tmp_path):
    """A network fitted long enough reproduces most of the oracle's actions on the states it was fitted to.
    Measured over seeds 0-4: 0.946-0.994 (seed 0: 0.982 also with one thread and with bf16), so 0.9 leaves 0.046."""
    config = compose_config(*TINY, "imitate.episodes=24", "imitate.epochs=40")
    rows = imitate(config, tmp_path)["rounds"]
    assert rows[0]["accuracy"] >= 0.9, rows


@pytest.mark.parametrize("override, needle", [("imitate.epochs=0", "imitate.epochs=0 must be"),
                                              ("imitate.dagger_rounds=-1", "imitate.dagger_rounds=-1 must be >= 0")])
def test_bad_imitation_settings_fail_in_one_line(override, needle, tmp_path):
    with pytest.raises(ConfigError, match=needle):
        validate(compose_config(*TINY, override))
    r = subprocess.run([sys.executable, "-m", "swarm_ppo.imitate", *TINY, override, f"hydra.run.dir={tmp_path}/run"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()
