"""Learning from the exact oracle (swarm_ppo/imitate.py): the labels are the oracle's actions, the fitted network
imitates them, and the written policy is one that evaluate reads."""

import dataclasses
import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

import swarm_ppo.learn.imitate as imitation
from swarm_ppo.control.baselines import OracleController
from swarm_ppo.core.config import ConfigError, validate
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.evaluation.evaluate import evaluate
from swarm_ppo.learn import checkpoint
from swarm_ppo.learn.checkpoint import CheckpointError
from swarm_ppo.learn.imitate import (
    drive,
    imitate,
    oracle_labels_along_its_plans,
    oracle_labels_from_here,
    pack_views,
    unpack_views,
)
from swarm_ppo.maps.dataset import training_maps
from swarm_ppo.planning.drift_cost import drift_cost_to_go
from swarm_ppo.planning.oracle import solve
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


def test_under_drift_the_clone_labels_are_fresh_plans_from_the_drifted_states(tmp_path):
    """With Brownian drift the cloning round drives the replanning oracle: every label is the first action of an
    optimal plan from the state it labels (independently: the optimum from there after that action is one step
    shorter at no more collisions), although the drift moved the particles off any plan made at the start."""
    config = validate(compose_config(*TINY, "env.brownian=0.3", "imitate.episodes=12"))
    env = SwarmEnv(config.env, training_maps(config), 8, seed=0)
    mpc = imitation.ReplanningOracleController(config.eval.oracle_mpc_budget)
    labels, _ = drive(env, mpc, 12, imitation.mpc_labels(mpc), False, "")
    moves = env.moves.numpy()
    checked = 0
    for i in range(len(labels)):
        grid, left = env.maps.obstacles[int(labels.map_index[i])], env.max_steps - int(labels.steps[i])
        here = solve(grid, labels.positions[i].numpy(), moves, "pass", left)
        nxt, hit = env.successors(labels.positions[i][None], labels.map_index[i][None], env.moves[labels.action[i]])
        active = ~labels.positions[i].eq(env.upper).all(-1)
        moved = torch.where(active[:, None], nxt[0], labels.positions[i])
        if bool(moved.eq(env.upper).all(-1).all()):
            continue
        after = solve(grid, moved.numpy(), moves, "pass", left - 1)
        assert after.steps == here.steps - 1 and after.collisions + int((hit[0] & active).sum()) == here.collisions
        checked += 1
    assert checked > 50
    config = compose_config(*TINY, "env.brownian=0.3", "imitate.episodes=16", "imitate.epochs=1")
    assert imitate(config, tmp_path)["rounds"][0]["labels"] > 16


def tracker_would_take(env, labels, brownian: float) -> list[bool]:
    """For each label: is it an action the drift-aware tracker could take there, for some undelivered particle it
    could be tracking? Restated from its rule: the action minimises that particle's expected cost (W after the move
    plus env.potential_collision_cost per collision), and among those the others' summed cost. W from
    `drift_cost_to_go` (Brownian only: no carry), solved here per map and target."""
    cost, fields, fits = env.cfg.potential_collision_cost, {}, []
    for i in range(len(labels)):
        m, goal = int(labels.map_index[i]), int((labels.target[i] * env.strides).sum())
        if (m, goal) not in fields:
            zeros = torch.zeros(1, env.voxels)
            fields[m, goal] = drift_cost_to_go(env.obstacles[m][None], env.moves, env.cfg.obstacles, cost,
                                               torch.tensor([goal]), zeros.long(), zeros, brownian, 0.0)[1][0]
        w = fields[m, goal]
        here = labels.positions[i]  # (P, 3)
        nxt, hit = env.successors(here[None].expand(env.num_actions, -1, -1),
                                  labels.map_index[i].expand(env.num_actions), env.moves[:, None])  # (A, P, 3)
        value = (w[(nxt * env.strides).sum(-1)] + cost * hit).T  # (P, A)
        active = ~here.eq(labels.target[i]).all(-1) & torch.isfinite(w[(here * env.strides).sum(-1)])
        others = torch.where(active[:, None], value, 0).sum(0)  # (A,)
        a = int(labels.action[i])
        best = value <= value.amin(1, keepdim=True)  # (P, A): each particle's cheapest actions
        fits.append(any(bool(best[p, a]) and bool(others[a] <= others[best[p]].min())
                        for p in active.nonzero().flatten().tolist()))
    return fits


def test_the_drift_track_teacher_labels_what_the_tracker_does(tmp_path):
    """imitate.teacher=drift_track: in the cloning round (the tracker drives) and in a DAgger round (a second tracker
    follows a policy's episodes) every label is an action the tracker's rule allows from the drifted state."""
    config = validate(compose_config(*TINY, "env.brownian=0.3", "imitate.teacher=drift_track"))
    env = SwarmEnv(config.env, training_maps(config), 8, seed=0)
    track = imitation.DriftTrackController()
    labels, outcome = drive(env, track, 8, lambda env, action: action, False, "")
    assert len(labels) > 50 and all(tracker_would_take(env, labels, 0.3))
    net = imitation.model.build(config.model, config.env, env.maps.size, env.num_actions, config.compute)
    labels, _ = drive(env, imitation.PolicyController(net, greedy=False), 8,
                      imitation.controller_labels(imitation.DriftTrackController()), False, "")
    assert len(labels) > 50 and all(tracker_would_take(env, labels, 0.3))
    shuffled = dataclasses.replace(labels, action=labels.action[torch.randperm(len(labels))])
    assert not all(tracker_would_take(env, shuffled, 0.3))  # the check can fail
    rows = imitate(compose_config(*TINY, "env.brownian=0.3", "imitate.teacher=drift_track", "imitate.episodes=8",
                                  "imitate.dagger_rounds=1", "imitate.dagger_episodes=8", "imitate.epochs=1"),
                   tmp_path)["rounds"]
    assert [r["round"] for r in rows] == [0, 1] and rows[1]["labels"] > rows[0]["labels"] > 8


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
                                              ("imitate.dagger_rounds=-1", "imitate.dagger_rounds=-1 must be >= 0"),
                                              ("imitate.labels=one", "imitate.labels='one' is not allowed"),
                                              ("imitate.teacher=compaction", "imitate.teacher='compaction' is not"),
                                              ("imitate.teacher=drift_track imitate.labels=optimal_set",
                                               "imitate.labels='optimal_set' needs imitate.teacher='oracle'")])
def test_bad_imitation_settings_fail_in_one_line(override, needle, tmp_path):
    with pytest.raises(ConfigError, match=needle):
        validate(compose_config(*TINY, *override.split()))
    r = subprocess.run([sys.executable, "-m", "swarm_ppo.imitate", *TINY, *override.split(),
                        f"hydra.run.dir={tmp_path}/run"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


TARGETS = ["experiment=target1", "data.num_maps=30", "ppo.num_envs=8", "logger.progress=false"]


def test_ppo_starts_from_an_imitated_actor_and_warms_its_critic_up(tmp_path):
    """ppo.init_policy loads the fitted network; during ppo.critic_warmup_iterations only the critic moves, after
    them everything does."""
    from swarm_ppo.learn.train import train

    imitate(compose_config(*TARGETS, "imitate.episodes=16", "imitate.epochs=2"), tmp_path / "bc")
    fitted = checkpoint.load(tmp_path / "bc" / "policy.pt")["model"]
    smoke = [*TARGETS, f"ppo.init_policy={tmp_path}/bc/policy.pt", "ppo.rollout_steps=8", "ppo.epochs=1",
             "ppo.minibatches=2", "logger.checkpoint_every_iterations=1"]

    def moved(state):
        return {name for name, w in state.items() if not torch.equal(w, fitted[name])}
    train(compose_config(*smoke, "ppo.critic_warmup_iterations=1", "ppo.total_episodes=1"), tmp_path / "warm")
    after_one = checkpoint.load(tmp_path / "warm" / "checkpoints" / "iter000001.pt")["model"]
    assert moved(after_one) == {name for name in fitted if name.startswith("critic.")}
    train(compose_config(*smoke, "ppo.total_episodes=1"), tmp_path / "cold")
    assert moved(checkpoint.load(tmp_path / "cold" / "checkpoints" / "iter000001.pt")["model"]) == set(fitted)
    # The run records the bytes it started from; a resume never reads the file, so it goes on without it.
    record = json.loads((tmp_path / "warm" / "init_policy.json").read_text())
    policy = tmp_path / "bc" / "policy.pt"
    assert record == {"init_policy": str(policy.resolve()), "sha256": hashlib.sha256(policy.read_bytes()).hexdigest()}
    policy.unlink()
    summary = train(compose_config(*smoke, "ppo.critic_warmup_iterations=1", "ppo.total_episodes=2",
                                   f"resume={tmp_path / 'warm'}"))  # the same command line, longer
    assert summary["episodes"] >= 2


def test_a_policy_of_another_network_is_refused_before_training_starts(tmp_path):
    from swarm_ppo.learn.train import train

    imitate(compose_config(*TARGETS, "imitate.episodes=8", "imitate.epochs=1"), tmp_path / "bc")
    r = subprocess.run([sys.executable, "-m", "swarm_ppo.train", *TARGETS, "model.feature_dim=32",
                        f"ppo.init_policy={tmp_path}/bc/policy.pt", f"hydra.run.dir={tmp_path}/run"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "model.feature_dim: checkpoint 64 vs run 32" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "run").exists()
    with pytest.raises(CheckpointError, match=r"model.value_head: checkpoint linear vs run tanh"):
        train(compose_config(*TARGETS, "model.value_head=tanh", f"ppo.init_policy={tmp_path}/bc/policy.pt"),
              tmp_path / "run")
    assert not (tmp_path / "run").exists()
    with pytest.raises(ConfigError, match=r"^ppo.init_policy=\S+/gone.pt: no such checkpoint or policy file$"):
        train(compose_config(*TARGETS, f"ppo.init_policy={tmp_path}/gone.pt"), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_labels_with_random_targets_keep_each_episodes_target_and_view():
    """With a per-episode target a label carries its own target, its first action starts an optimal plan to
    that target (a fresh solve), and the view stored with it shows that target's cost-to-go (an independent
    field from cost_to_go.distances) although the env has moved on to other episodes' targets."""
    from swarm_ppo.planning.cost_to_go import distances

    config = validate(compose_config(*TARGETS))
    env = SwarmEnv(config.env, training_maps(config), 8, seed=0)
    oracle = OracleController()
    labels, outcome = drive(env, oracle, 24, oracle_labels_along_its_plans(oracle), False, "")
    assert outcome["reached_all_rate"] == 1.0
    assert len({tuple(t) for t in labels.target.tolist()}) > 8  # many episodes' targets, not one
    moves = env.moves.numpy()
    n, m, l = env.maps.obstacles.shape[1:]
    for i in range(0, len(labels), 5):
        grid = env.maps.obstacles[int(labels.map_index[i])]
        target = labels.target[i]
        here = solve(grid, labels.positions[i].numpy(), moves, "pass", env.max_steps - int(labels.steps[i]),
                     target=target.numpy())
        assert here.delivered and here.steps >= 1
        field = distances(torch.as_tensor(grid)[None], env.moves, "pass", config.env.potential_collision_cost,
                          torch.tensor([int(target[0]) * m * l + int(target[1]) * l + int(target[2])]))[0]
        flat = labels.positions[i] @ torch.tensor([m * l, l, 1])
        centre = unpack_views(labels.obs[i:i + 1], config.env)[0, :, 4, 2, 2, 2]  # (P,) own D(p) / max_steps
        torch.testing.assert_close(centre, field[flat].float() / env.max_steps)


def test_packed_views_give_back_every_observation_exactly():
    """Labels keep ego views packed (each channel constant over a view once per particle); unpacked they equal the
    env's views bit for bit, at states of whole episodes (so the constant channels really are constant over each
    view), in three fifths of the memory (377 of 625 numbers per particle)."""
    config = validate(compose_config(*TARGETS))
    env = SwarmEnv(config.env, training_maps(config), 4, seed=0)
    obs = env.reset()
    generator = torch.Generator().manual_seed(0)
    for _ in range(12):
        packed = pack_views(obs, config.env)
        assert torch.equal(unpack_views(packed, config.env), obs)
        assert packed.shape[2] == 3 * 125 + 2 and obs[0, 0].numel() == 5 * 125  # 3 varying channels of 5
        obs, *_ = env.step(torch.randint(env.num_actions, (env.num_envs,), generator=generator))
    grid = validate(compose_config("experiment=exp1"))
    views = torch.randint(0, 5, (3, 1, 10, 10, 10), dtype=torch.uint8)
    assert pack_views(views, grid.env) is views and unpack_views(views, grid.env) is views  # grids stay as they are


def test_a_second_drive_meets_new_targets_on_the_same_maps():
    """Each drive (the cloning round, then each DAgger round) numbers its episodes on from the last one, so its
    random targets are new draws: the first state of each map in round 2 has another target than in round 1."""
    config = validate(compose_config(*TARGETS))
    env = SwarmEnv(config.env, training_maps(config), 8, seed=0)
    oracle = OracleController()

    def first_targets(labels):  # map -> target of the first labelled state on it (steps 0: an episode's start)
        starts = labels.steps == 0
        return {int(m): tuple(t) for m, t in zip(labels.map_index[starts].tolist()[::-1],
                                                 labels.target[starts].tolist()[::-1], strict=True)}
    one = first_targets(drive(env, oracle, 8, oracle_labels_along_its_plans(oracle), False, "")[0])
    two = first_targets(drive(env, oracle, 8, oracle_labels_along_its_plans(oracle), False, "")[0])
    assert set(range(8)) <= set(one) & set(two)  # both drives start on maps 0..7
    assert sum(one[m] != two[m] for m in range(8)) >= 7  # a repeat is a 1-in-hundreds draw per map


def test_labels_from_here_plan_to_the_episodes_target():
    config = validate(compose_config(*TARGETS))
    env = SwarmEnv(config.env, training_maps(config), 8, seed=1)
    env.reset()
    labels = oracle_labels_from_here(200_000)(env, torch.zeros(8, dtype=torch.long))
    for b in range(8):
        plan = solve(env.maps.obstacles[int(env.map_index[b])], env.positions[b].numpy(), env.moves.numpy(), "pass",
                     env.max_steps, target=env.target[b].numpy())
        assert int(labels[b]) == int(plan.actions[0])


def test_shielded_dagger_rollouts_take_only_safe_actions(tmp_path, monkeypatch):
    """imitate.shield: every action of a DAgger rollout is one that `safe_actions` allows (where any is safe), and
    the rollouts did run; without the key the same check finds unsafe actions taken, so it can fail. Measured
    without the key: 10-25 unsafe actions in 1,200 steps over seeds 0-4, 13 for seed 0 also with one thread and
    with bf16, against the bound > 0."""
    from swarm_ppo.control.policy import PolicyController
    from swarm_ppo.control.shield import safe_actions

    seen = {"steps": 0, "unsafe": 0}

    class Checked(PolicyController):
        def __call__(self, env, obs):
            action = super().__call__(env, obs)
            safe = safe_actions(env)
            seen["steps"] += len(action)
            seen["unsafe"] += int((~safe.gather(1, action[:, None])[:, 0]).sum())
            return action

    monkeypatch.setattr(imitation, "PolicyController", Checked)
    rounds = ["imitate.episodes=8", "imitate.dagger_rounds=1", "imitate.dagger_episodes=24", "imitate.epochs=1"]
    imitate(compose_config(*TINY, *rounds, "imitate.shield=true"), tmp_path / "shielded")
    assert seen["steps"] > 0 and seen["unsafe"] == 0, seen
    seen.update(steps=0, unsafe=0)
    imitate(compose_config(*TINY, *rounds), tmp_path / "plain")  # a barely fitted policy bumps into obstacles
    assert seen["steps"] > 0 and seen["unsafe"] > 0, seen


@pytest.mark.parametrize("experiment", ["nav1", "target1_block"])
def test_optimal_sets_hold_the_label_and_exactly_the_optimal_moves(experiment):
    """imitate.labels=optimal_set: each label's set holds the oracle's own action, and an action is in it iff one
    step of it in the env (env.successors), then a fresh plan from there over the steps left, costs the optimum of
    a fresh plan from the state (fewest collisions then steps on nav1, fewest steps on target1_block). Many
    states have more than one optimal move."""
    config = validate(compose_config(f"experiment={experiment}", *TINY[1:]))
    objective = config.eval.oracle_objective
    env = SwarmEnv(config.env, training_maps(config), 8, seed=0)
    oracle = OracleController(objective=objective)
    labels, _ = drive(env, oracle, 12, oracle_labels_along_its_plans(oracle), False, "")
    allowed = imitation.optimal_sets(env, labels, 200_000, objective, False)
    assert allowed[torch.arange(len(labels)), labels.action].all()
    assert (allowed.sum(1) > 1).float().mean() > 0.4  # measured 0.62-0.72 over seeds 0-3
    moves, mode = env.moves.numpy(), config.env.obstacles
    for i in range(0, len(labels), 9):
        grid, target = env.maps.obstacles[int(labels.map_index[i])], labels.target[i]
        left = env.max_steps - int(labels.steps[i])
        here = solve(grid, labels.positions[i].numpy(), moves, mode, left, target=target.numpy(), objective=objective)
        active = ~labels.positions[i].eq(target).all(-1)
        for a in range(env.num_actions):
            nxt, hit = env.successors(labels.positions[i][None], labels.map_index[i][None], env.moves[a])
            after = torch.where(active[:, None], nxt[0], labels.positions[i])
            first = int((hit[0] & active).sum())
            rest = solve(grid, after.numpy(), moves, mode, left - 1, target=target.numpy(), objective=objective)
            if objective == "steps":
                optimal = rest.delivered and 1 + rest.steps == here.steps
            else:
                optimal = rest.delivered and (first + rest.collisions, 1 + rest.steps) == (here.collisions, here.steps)
            assert bool(allowed[i, a]) == optimal, (i, a)


def test_set_cross_entropy_is_the_log_of_the_allowed_probability():
    logits = torch.tensor([[1.0, 2.0, 0.5], [0.0, -1.0, 3.0]])
    one = torch.tensor([[False, True, False], [True, False, False]])
    torch.testing.assert_close(imitation.set_cross_entropy(logits, one),
                               torch.nn.functional.cross_entropy(logits, torch.tensor([1, 0])))
    two = torch.tensor([[True, True, False], [False, True, True]])
    p = torch.softmax(logits, 1)
    expected = -(torch.log(p[0, 0] + p[0, 1]) + torch.log(p[1, 1] + p[1, 2])) / 2
    torch.testing.assert_close(imitation.set_cross_entropy(logits, two), expected)


def test_fitting_optimal_sets_puts_the_argmax_in_the_set(tmp_path):
    """imitate.labels=optimal_set end to end: the run records how many actions a label allows (more than one on
    average), and the fitted network's argmax is an optimal action on most labelled states. Measured over seeds 0-3,
    with two threads and with one (other rounding: the losses differ from the 8th digit): 2.18-2.20 actions per
    label, accuracy 0.991 on every seed, so 1.2 and 0.9 leave 0.98 and 0.09."""
    config = compose_config(*TINY, "imitate.episodes=24", "imitate.epochs=40", "imitate.labels=optimal_set")
    rows = imitate(config, tmp_path)["rounds"]
    assert rows[0]["allowed_per_label"] > 1.2 and rows[0]["accuracy"] >= 0.9, rows
