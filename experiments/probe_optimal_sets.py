"""What labelling every optimal first action costs on target5_block (imitate.labels=optimal_set), and what searching
each successor within the optimum's steps - 1 saves against searching it within the steps left:
    python experiments/probe_optimal_sets.py [--episodes 16]
prints one JSON line: labels, seconds per label for the fresh plan alone (`search`) and for the set both ways, the
mean set size, whether both ways gave the same sets where both searches finished, and how many labels got no set
(a successor's search ran out of its 200,000-state budget) each way."""

import argparse
import json
import time

import numpy as np
import torch

import swarm_ppo.planning.oracle as oracle
from swarm_ppo.control.baselines import OracleController
from swarm_ppo.core.cli import compose_config
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.learn.imitate import drive, oracle_labels_along_its_plans
from swarm_ppo.maps.dataset import training_maps


def sets_searching_the_steps_left(tables, starts, horizon, budget):
    """optimal_first_actions with each successor searched within horizon - 1 (the first version)."""
    searched_within = oracle._search
    calls = []

    def wide(nxt, hit, min_steps, min_collisions, start, steps, budget_):
        wide_steps = steps if not calls else horizon - 1  # the first call plans from the start itself
        calls.append(steps)
        return searched_within(nxt, hit, min_steps, min_collisions, start, wide_steps, budget_)
    oracle._search = wide
    try:
        return oracle.optimal_first_actions(tables, starts, horizon, budget)
    finally:
        oracle._search = searched_within


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=16)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = compose_config(["experiment=target5_block", "ppo.num_envs=8", "logger.progress=false"])
    env = SwarmEnv(config.env, training_maps(config), 8, seed=0)
    expert = OracleController(objective="steps")
    labels, _ = drive(env, expert, args.episodes, oracle_labels_along_its_plans(expert), False, "")
    moves = env.moves.numpy()
    rows = []
    for i in range(len(labels)):
        tables = oracle.prepare(env.maps.obstacles[int(labels.map_index[i])], moves, "block",
                                labels.target[i].numpy(), "steps")
        starts, left = labels.positions[i].numpy(), env.max_steps - int(labels.steps[i])
        oracle.optimal_first_actions(tables, starts, left)  # numba compiled and warm for both
        t0 = time.perf_counter()
        oracle.search(tables, starts, left)
        t1 = time.perf_counter()
        tight = oracle.optimal_first_actions(tables, starts, left)
        t2 = time.perf_counter()
        wide = sets_searching_the_steps_left(tables, starts, left, 200_000)
        t3 = time.perf_counter()
        rows.append((t1 - t0, t2 - t1, t3 - t2, None if tight is None else int(tight.sum()),
                     tight is None or wide is None or bool((tight == wide).all()), tight is None, wide is None))
    plan, tight, wide = (float(np.median([r[k] for r in rows])) for k in range(3))
    print(json.dumps({"labels": len(rows), "median_s_plan": plan, "median_s_set_tight": tight,
                      "median_s_set_steps_left": wide, "mean_s_set_tight": float(np.mean([r[1] for r in rows])),
                      "mean_s_set_steps_left": float(np.mean([r[2] for r in rows])),
                      "mean_set_size": float(np.mean([r[3] for r in rows if r[3] is not None])),
                      "same_sets_where_both_finish": all(r[4] for r in rows),
                      "unfinished_tight": sum(r[5] for r in rows), "unfinished_steps_left": sum(r[6] for r in rows)}))


if __name__ == "__main__":
    main()
