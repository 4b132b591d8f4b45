"""The controllers made for drift (issue 44): the drift-aware cost-to-go (planning/drift_cost.py) against a
hand-solved corridor and against the env's own episodes (Monte Carlo), `drift_descend` and `compaction_mpc`
reducing to `descend` and `compaction` when nothing drifts, and both beating their drift-blind selves."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from swarm_ppo.control.baselines import make_baseline
from swarm_ppo.core.config import DataConfig, EnvConfig
from swarm_ppo.core.moves import MOVES
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.maps import dataset
from swarm_ppo.planning.cost_to_go import distances
from swarm_ppo.planning.drift_cost import drift_cost_to_go
from tests.conftest import make_mapset


def zero_flow(n: int, voxels: int) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.zeros(n, voxels, dtype=torch.long), torch.zeros(n, voxels)


def test_without_drift_the_field_is_the_deterministic_one():
    """Brownian, flow and slips at 0: V and W are `distances` exactly (inf where the target cannot be reached)."""
    cfg = EnvConfig(obstacles="block")
    maps = dataset.generate(DataConfig(size=[8, 8, 8], max_obstacles=20, max_obstacle_size=4, num_maps=4), cfg,
                            seed=2, num_maps=4)
    obstacles, moves = torch.from_numpy(maps.obstacles), torch.from_numpy(MOVES["paper12"])
    targets = torch.tensor([511, 300, 73, 0])
    targets = torch.where(obstacles.reshape(4, -1).gather(1, targets[:, None]).squeeze(1), 511, targets)
    reference = distances(obstacles, moves, "block", 10.0, targets)
    value, after = drift_cost_to_go(obstacles, moves, "block", 10.0, targets, *zero_flow(4, 512), 0.0, 0.0)
    assert torch.equal(value, reference) and torch.equal(after, reference)


def test_a_corridor_under_brownian_kicks_and_slips_is_the_hand_solved_chain():
    """A 5 x 1 x 1 corridor, target at x = 4: the best action is always +x. A kick stays inside only along x
    (2 of 26 directions: x - 1 and x + 1; the rest leave the map and are refused); a slip applies one of the 11
    other paper12 actions uniformly (those without +x stay put, clamped, or step back). The expected costs solve a
    linear system we write down by hand and solve with numpy."""
    b, e = 0.3, 0.2
    moves = MOVES["paper12"]
    obstacles = torch.zeros(1, 5, 1, 1, dtype=torch.bool)
    value, after = drift_cost_to_go(obstacles, torch.from_numpy(moves), "pass", 10.0, torch.tensor([4]),
                                    *zero_flow(1, 5), b, e)
    dx = moves[:, 0]
    others = [d for i, d in enumerate(dx) if i != int(np.flatnonzero((moves == [1, 0, 0]).all(1))[0])]
    # unknowns V(0..3), W(0..3); V(4) = W(4) = 0
    a_matrix, rhs = np.zeros((8, 8)), np.zeros(8)
    for x in range(4):
        row = x  # V(x) = 1 + (1 - e) W(x + 1) + e * mean over the other actions of W(clamp(x + dx))
        a_matrix[row, x] = 1.0
        rhs[row] = 1.0
        if x + 1 < 4:
            a_matrix[row, 4 + x + 1] -= 1 - e
        for d in others:
            y = min(max(x + d, 0), 4)
            if y < 4:
                a_matrix[row, 4 + y] -= e / len(others)
        row = 4 + x  # W(x) = (1 - b) V(x) + b/26 (V(x - 1 or x) + V(x + 1)) + b * 24/26 V(x)
        a_matrix[row, 4 + x] = 1.0
        for y, weight in ((x, 1 - b + b * 24 / 26), (max(x - 1, 0), b / 26), (x + 1, b / 26)):
            if y < 4:
                a_matrix[row, y] -= weight
    solved = np.linalg.solve(a_matrix, rhs)
    np.testing.assert_allclose(value[0, :4].numpy(), solved[:4], rtol=1e-5)
    np.testing.assert_allclose(after[0, :4].numpy(), solved[4:], rtol=1e-5)


def test_the_expected_cost_is_what_the_env_charges_one_particle_on_average():
    """Monte Carlo against the env itself: one particle on a blob map with flow, Brownian kicks and slips, steered
    by drift_descend (the greedy policy of the drift-aware values, optimal for one particle). The mean over 3,000
    episodes of steps + w * collisions to the target equals V at the start, within 4 standard errors: the values
    model the env's own order of perturbations, walls and deliveries."""
    torch.manual_seed(0)
    cfg = EnvConfig(num_particles=1, start_box=7, max_steps=400, obstacles="pass", flow_strength=0.8,
                    brownian=0.2, actuation_error=0.1, potential_collision_cost=3.0, target="point",
                    target_point=[5, 6, 4])
    maps = dataset.generate(DataConfig(size=[8, 8, 8], max_obstacles=12, max_obstacle_size=4, num_maps=1), cfg,
                            seed=7, num_maps=1)
    env = SwarmEnv(cfg, maps, num_envs=500, seed=3)
    controller = make_baseline("drift_descend")
    obs = env.reset()
    drift = env.perturbations
    target = torch.tensor([int((env.target[0] * env.strides).sum())])
    value, _ = drift_cost_to_go(env.obstacles, env.moves, "pass", 3.0, target, drift.carry_direction,
                                drift.carry_probability, 0.2, 0.1)
    start_value = value[0, (env.positions[:, 0] * env.strides).sum(-1)]  # (B,)
    cost = torch.zeros(env.num_envs)
    gaps = []
    while len(gaps) < 3000:
        obs, _, _, truncated, info = env.step(controller(env, obs))
        cost += 1.0 + 3.0 * info.collisions
        assert not bool(truncated.any())
        for b in info.done_index.tolist():
            gaps.append(float(cost[b] - start_value[b]))
        cost[info.done_index] = 0.0
        start_value[info.done_index] = value[0, (env.positions[info.done_index, 0] * env.strides).sum(-1)]
    gaps = np.array(gaps)
    assert gaps.std() > 1.0  # the drift made the costs vary
    assert abs(gaps.mean()) < 4 * gaps.std() / np.sqrt(len(gaps)), (gaps.mean(), gaps.std())


def run(controller_name: str, cfg: EnvConfig, maps, episodes: int, **kwargs) -> tuple[list, float]:
    """Each episode's actions and the mean delivered fraction of `episodes` episodes, one env per map."""
    env = SwarmEnv(cfg, maps, num_envs=len(maps.obstacles), seed=0)
    controller = make_baseline(controller_name, **kwargs)
    obs = env.reset()
    actions, delivered = [], []
    while len(delivered) < episodes:
        a = controller(env, obs)
        actions.append(a.clone())
        obs, _, _, _, info = env.step(a)
        delivered += (info.final_delivered.float().mean(1)).tolist()
    return actions, float(np.mean(delivered[:episodes]))


@pytest.mark.parametrize(("drifting", "blind"), [("drift_descend", "descend"), ("compaction_mpc", "compaction"),
                                                 ("drift_track", None)])
def test_without_drift_each_is_its_drift_blind_self_action_for_action(drifting, blind):
    cfg = EnvConfig(num_particles=4, start_box=3, target="random")
    maps = dataset.generate(DataConfig(size=[10, 10, 10], max_obstacles=30, max_obstacle_size=4, num_maps=8), cfg,
                            seed=4, num_maps=8)
    ours, _ = run(drifting, cfg, maps, 16)
    theirs, _ = run(blind, cfg, maps, 16) if blind else (TrackOnTheDeterministicField.actions(cfg, maps, 16), None)
    assert all(torch.equal(a, b) for a, b in zip(ours, theirs, strict=True))


def test_drift_track_without_its_drift_aware_field_tracks_on_the_deterministic_one_under_drift():
    """eval.drift_aware=false, the lever's ablation: under Brownian drift and flow, drift_track reading the
    deterministic field is the Python restatement on that field, action for action (the same draws)."""
    cfg = EnvConfig(num_particles=4, start_box=3, target="random", brownian=0.2, flow_strength=0.5)
    maps = dataset.generate(DataConfig(size=[10, 10, 10], max_obstacles=30, max_obstacle_size=4, num_maps=8), cfg,
                            seed=5, num_maps=8)
    ours, _ = run("drift_track", cfg, maps, 16, drift_aware=False)
    assert all(torch.equal(a, b) for a, b in
               zip(ours, TrackOnTheDeterministicField.actions(cfg, maps, 16), strict=True))


class TrackOnTheDeterministicField:
    """drift_track restated on the deterministic field, particle by particle in Python: the reference for its
    drift-free episodes."""

    @staticmethod
    def actions(cfg: EnvConfig, maps, episodes: int) -> list[torch.Tensor]:
        env = SwarmEnv(cfg, maps, num_envs=len(maps.obstacles), seed=0)
        env.reset()
        w = cfg.potential_collision_cost
        fields, tracked, out, done = {}, [-1] * env.num_envs, [], 0
        while done < episodes:
            dest, hit = env.successors(env.positions[:, :, None, :], env.map_index, env.moves)  # (B, P, A, 3)
            chosen = []
            for b in range(env.num_envs):
                target = int((env.target[b] * env.strides).sum())
                key = (int(env.map_index[b]), target)
                if key not in fields:
                    fields[key] = distances(env.obstacles[key[0]][None], env.moves, cfg.obstacles, w,
                                            torch.tensor([target]))[0]
                field = fields[key]
                if int(env.steps[b]) == 0:
                    tracked[b] = -1
                here = field[(env.positions[b] * env.strides).sum(-1)]
                active = [p for p in range(env.num_particles)
                          if not bool(env.delivered[b, p]) and bool(torch.isfinite(here[p]))]
                if tracked[b] not in active:
                    tracked[b] = min(active, key=lambda p: (float(here[p]), p)) if active else -1
                value = field[(dest[b] * env.strides).sum(-1)] + w * hit[b]  # (P, A)
                t = max(tracked[b], 0)
                best = float(value[t].min())
                ties = [a for a in range(env.num_actions) if float(value[t, a]) <= best]
                others = {a: float(sum(value[p, a] for p in active)) for a in ties}
                chosen.append(min(ties, key=lambda a: (others[a], a)))
            action = torch.tensor(chosen)
            out.append(action)
            *_, info = env.step(action)
            done += len(info.done_index)
        return out


def test_drift_descend_gets_one_particle_in_more_often_than_descend_against_the_flow():
    """One particle against a strong flow with kicks: charging moves against the expected drift delivers more
    within the step budget than descending the drift-blind field (both on the same maps, starts and draws)."""
    cfg = EnvConfig(num_particles=1, start_box=3, max_steps=40, flow_strength=1.0, flow_inlet="target",
                    brownian=0.2)
    maps = dataset.generate(DataConfig(size=[10, 10, 10], max_obstacles=40, max_obstacle_size=4, num_maps=32),
                            cfg, seed=9, num_maps=32)
    _, aware = run("drift_descend", cfg, maps, 256)
    _, blind = run("descend", cfg, maps, 256)
    assert aware > blind, (aware, blind)


def test_a_drifting_particle_is_replanned_and_a_plan_left_alone_is_followed(monkeypatch):
    """compaction_mpc on an open map with one particle: it plans at the start and then exactly on the steps after
    a kick moved the particle (a kick that delivers it ends the episode with no plan after it)."""
    import swarm_ppo.control.baselines as baselines

    grid = np.zeros((1, 6, 6, 6), dtype=bool)
    cfg = EnvConfig(num_particles=1, start_box=1, max_steps=60, brownian=0.3, target="point", target_point=[4, 3, 2])
    env = SwarmEnv(cfg, make_mapset(grid, [[(0, 0, 0)]], [[(0, 0, 0)]]), num_envs=1, seed=1)
    controller = make_baseline("compaction_mpc")
    calls = []
    original = baselines.compaction_plan
    monkeypatch.setattr(baselines, "compaction_plan", lambda *a, **k: calls.append(1) or original(*a, **k))
    obs = env.reset()
    episodes, kicks, total = [], 0, 0
    while len(episodes) < 8:
        before = len(calls)
        obs, _, _, _, info = env.step(controller(env, obs))
        kicks += int(info.drift_moves[0])
        if len(info.done_index):
            episodes.append((kicks, len(calls) - total))
            total, kicks = len(calls), 0
        assert len(calls) - before <= 1
    assert sum(k for k, _ in episodes) > 0 and all(c in (k, k + 1) for k, c in episodes), episodes


def test_replay_under_drift_records_the_dose_closed_loop_and_blind(tmp_path):
    """`python -m swarm_ppo.replay` with Brownian drift: the shipped nav1.pt closed loop and its action sequences
    played blind on the next map both meet the drift (kicks made and refused) and both record the delivered
    fraction. (At the corner both deliver everything: the clamp takes in what is pushed long enough, and past a
    sequence's end the blind replay pushes into the corner.)"""
    import json
    import subprocess
    import sys
    from pathlib import Path

    model = Path(__file__).resolve().parents[1] / "experiments" / "models" / "nav1.pt"
    out = tmp_path / "replay.json"
    subprocess.run([sys.executable, "-m", "swarm_ppo.replay", "experiment=nav1", f"eval.checkpoint={model}",
                    "env.brownian=0.2", "eval.num_maps=40", "torch_threads=1", "logger.progress=false",
                    f"eval.out={out}", f"hydra.run.dir={tmp_path}"], check=True, capture_output=True)
    result = json.loads(out.read_text())
    for mode in ("greedy", "sampled"):
        for run in ("closed_loop", "open_loop_replay"):
            summary = result[mode][run]
            assert 0 <= summary["delivered_fraction"]["mean"] <= 1, (mode, run)
            assert summary["drift_moves_per_episode"]["mean"] > 0 and summary["drift_refused_per_episode"]["mean"] > 0


@pytest.mark.parametrize("brownian", [0.0, 0.5])
def test_the_revisit_guard_forgets_exactly_when_a_drift_moved_the_swarm(brownian):
    """eval.avoid_revisits under drift: the guard's history holds every state since the episode's start or since
    the last step on which the state was none of the predicted successors (a kick moved a particle); without drift
    nothing is ever forgotten."""
    from swarm_ppo.control.revisits import RevisitGuard
    from swarm_ppo.control.rules import successors_flat

    grid = np.zeros((1, 6, 6, 6), dtype=bool)
    cfg = EnvConfig(num_particles=2, start_box=1, max_steps=30, brownian=brownian, target="point",
                    target_point=[5, 5, 5])
    env = SwarmEnv(cfg, make_mapset(grid, [[(0, 0, 0)]], [[(0, 0, 0), (1, 0, 0)]]), num_envs=1, seed=4)
    env.reset()
    guard, generator = RevisitGuard(), torch.Generator().manual_seed(0)
    since, forgot = 0, 0
    for _ in range(25):
        after, _ = successors_flat(env, env.positions)
        guard.revisits(env, after)
        kept = int((guard.history[0, :, 0] >= 0).sum())
        assert kept == since + 1, (kept, since)
        action = torch.randint(0, env.num_actions, (1,), generator=generator)
        predicted = after[0, :, int(action)]
        _, _, _, _, info = env.step(action)
        if len(info.done_index):
            break
        flat = (env.positions[0] * env.strides).sum(-1)
        drifted = not (after[0] == flat[:, None]).all(0).any()
        forgot += drifted
        since = 0 if drifted else since + 1
        if drifted:  # only a perturbation can leave the state off every predicted successor
            assert bool(info.drift_moves[0]) and not torch.equal(flat, predicted)
    assert (forgot > 0) == (brownian > 0)


def test_the_ablation_key_is_refused_where_there_is_no_field_to_ablate():
    from swarm_ppo.core.cli import compose_config
    from swarm_ppo.core.config import ConfigError

    with pytest.raises(ConfigError, match="eval.drift_aware=false.*eval.controller=oracle"):
        compose_config(["experiment=exp1", "eval.controller=oracle", "eval.drift_aware=false"])
    ablated = compose_config(["experiment=exp1", "eval.controller=drift_track", "eval.drift_aware=false"])
    assert not ablated.eval.drift_aware


def test_shipped_flow_track_policy_delivers_against_the_drift(tmp_path):
    """experiments/models/flow_track.pt (the clone of drift_track, experiment=flow_vessels_track, no decision-time
    rule) on 60 held-out 20^3 vessel maps at Brownian 0.1 + flow 0.5, 10 particles, random interior targets.
    Measured (docs/reliability.md, `python experiments/learning_margins.py flow_track_model`): over seeds 0-4 and
    seed 0 with oneDNN off, one thread and bf16, a dose of 0.913-0.947 sampled and 0.965-0.983 greedy. The bounds
    leave 0.063 and 0.065; the replanning oracle delivers 0.65 there, the plan made once 0.25."""
    from tests.learning import flow_track_model_outcome

    outcome = flow_track_model_outcome(tmp_path, "torch_threads=1")
    assert outcome["dose"] >= 0.85 and outcome["dose_greedy"] >= 0.90, outcome


def test_without_drift_the_held_hand_off_changes_no_episode_and_under_brownian_motion_it_does(tmp_path):
    """eval.hold_hand_off (the shipped nav_scale.pt's rules, 20 held-out 20^3 vessel maps, 10 particles): with
    nothing drifting a stack never splits, so every episode equals the one of the hand-off without the hold; at
    Brownian 0.1 the kicks split stacks and the episodes differ (the identity above is not vacuous)."""
    from swarm_ppo.evaluation import evaluate
    from tests.learning import NAV_SCALE_DRIFT, compose_config

    def episodes(*overrides):
        config = compose_config(*NAV_SCALE_DRIFT, "eval.num_maps=20", *overrides, f"eval.out={tmp_path}/e.json")
        return evaluate.evaluate(config, tmp_path)["rows"][0]["episodes"]

    still = [episodes("env.brownian=0", "eval.record_dose=true", f"eval.hold_hand_off={h}") for h in (True, False)]
    assert still[0] == still[1]
    kicked = [episodes(f"eval.hold_hand_off={h}") for h in (True, False)]
    assert kicked[0]["delivered_fraction"] != kicked[1]["delivered_fraction"]


def test_shipped_nav_scale_policy_keeps_the_dose_under_brownian_motion(tmp_path):
    """experiments/models/nav_scale.pt under its experiment's rules, the hand-off held (eval.hold_hand_off), on 60
    held-out 20^3 vessel maps at Brownian 0.1, 10 particles, the corner target. Measured (docs/reliability.md,
    `python experiments/learning_margins.py nav_scale_drift_model`): over seeds 0-4 and seed 0 with oneDNN off, one
    thread and bf16, a dose of 1.000 sampled and greedy in all 8 runs; the bounds (the issue's target) leave 0.05.
    Without the hold it delivers 0.00 there (experiments/flow.md), so the test fails if the hold stops acting."""
    from tests.learning import nav_scale_drift_model_outcome

    outcome = nav_scale_drift_model_outcome(tmp_path, "torch_threads=1")
    assert outcome["dose"] >= 0.95 and outcome["dose_greedy"] >= 0.95, outcome
