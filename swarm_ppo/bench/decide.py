"""`python -m swarm_ppo.bench decide`: what one decision costs as the map grows (issue 21). Per map size: an ego
policy's time per step for one swarm (its views rendered and the network run, greedy), the per-map cost-to-go
field the views read (computed once per map), the same policy's time on the same states under eval.shield and under
all three decision-time rules (eval.shield, eval.avoid_revisits, eval.stack_descend), the exact oracle's planning
time per episode with its budget, and the corner-compaction plan's (the strongest classical baseline, `pass` mode),
on the same maps and start sets. An ego network runs on any map size, so one checkpoint serves every row."""

from __future__ import annotations

import dataclasses
import statistics
import time

import numpy as np

from swarm_ppo.bench import variants
from swarm_ppo.control.policy import PolicyController
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.evaluation import evaluate
from swarm_ppo.evaluation.timing import machine
from swarm_ppo.learn.checkpoint import load_policy
from swarm_ppo.planning import oracle
from swarm_ppo.planning.gathering import compaction_plan

DEFAULT_CHECKPOINT = "experiments/models/nav5.pt"


def add_arguments(parser) -> None:
    parser.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT, help="an env.obs=ego run or policy file")
    parser.add_argument("--experiment", default="nav5", help="the checkpoint's experiment (env, reward, moves)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 40, 64], help="cube sides")
    parser.add_argument("--generators", nargs="+", default=["blobs", "rooms"], choices=["blobs", "rooms", "tunnels"])
    parser.add_argument("--particles", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=5, help="held-out maps per size, one episode each")
    parser.add_argument("--oracle-budget", type=int, default=200_000, help="labels the oracle expands per episode")


def _scaled_obstacles(config, side: int) -> list[str]:
    """Blob maps keep the experiment's obstacle density: the object count grows with the volume."""
    ratio = side**3 / np.prod(config.data.size)
    return [f"data.max_obstacles={max(1, round(config.data.max_obstacles * ratio))}"]


def bench(args) -> dict:
    base = variants.compose(args.experiment, variants.BASELINE, [])
    if base.env.obs != "ego":
        raise ValueError(f"--experiment {args.experiment} has env.obs={base.env.obs}; decision time across map "
                         "sizes needs an env.obs=ego policy")
    rows = []
    for generator in args.generators:
        for side in args.sizes:
            extra = [f"data.size=[{side},{side},{side}]", f"data.generator={generator}", "env.max_steps=null",
                     f"env.num_particles={args.particles}", f"eval.num_maps={args.episodes}",
                     f"eval.checkpoint={args.checkpoint}", "eval.greedy=true",
                     *(_scaled_obstacles(base, side) if generator == "blobs" else [])]
            rows.append(_row(variants.compose(args.experiment, variants.BASELINE, extra), generator, side, args))
    return {"benchmark": "decide", "machine": machine(), "checkpoint": args.checkpoint,
            "experiment": args.experiment, "particles": args.particles, "oracle_budget": args.oracle_budget,
            "results": rows}


def _row(config, generator: str, side: int, args) -> dict:
    count = config.env.num_particles
    maps = evaluate.with_start_sets(evaluate.held_out_maps(config, [count]), config.env, count,
                                    config.eval.data_seed)
    env_cfg = dataclasses.replace(config.env, starts="dataset")
    policy = PolicyController(load_policy(config.eval.checkpoint, dataclasses.asdict(config)), greedy=True)
    shielded = PolicyController(policy.model, greedy=True, shield=True)  # eval.shield: timed on the same states
    hybrid = PolicyController(policy.model, greedy=True, shield=True, avoid_revisits=True, stack_descend=True)
    prepare_s, step_s, shielded_s, hybrid_s, oracle_s, steps, delivered = [], [], [], [], [], [], []
    planned, optimal, oracle_steps, compaction_s = [], [], [], []
    for m in range(maps.num_maps):
        t0 = time.perf_counter()  # the per-map work an ego policy needs: its cost-to-go field and view table
        env = SwarmEnv(env_cfg, maps.subset(slice(m, m + 1)), 1, seed=config.seed)
        prepare_s.append(time.perf_counter() - t0)
        env.reset()
        done, taken = False, 0
        while not done:
            t0 = time.perf_counter()
            action = policy(env, env.observe(env.positions, env.map_index))
            step_s.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            shielded(env, env.observe(env.positions, env.map_index))
            shielded_s.append(time.perf_counter() - t0)
            t0 = time.perf_counter()  # its revisit guard records the state: called once on every state, in order
            hybrid(env, env.observe(env.positions, env.map_index))
            hybrid_s.append(time.perf_counter() - t0)
            _, _, terminated, truncated, _ = env.step(action)
            done, taken = bool(terminated[0] or truncated[0]), taken + 1
        steps.append(taken)
        delivered.append(bool(terminated[0]))

        t0 = time.perf_counter()
        result = oracle.solve(maps.obstacles[m], maps.starts[m, :count], env.moves.numpy(), config.env.obstacles,
                              env.max_steps, args.oracle_budget)
        oracle_s.append(time.perf_counter() - t0)
        planned.append(result.delivered)
        optimal.append(result.optimal)
        if result.delivered:
            oracle_steps.append(result.steps)
        if config.env.obstacles == "pass":  # every map is new, so none of its tables or routes is kept yet
            t0 = time.perf_counter()
            compaction_plan(maps.obstacles[m], maps.starts[m, :count], env.upper.numpy(), env.moves.numpy(),
                            env.max_steps)
            compaction_s.append(time.perf_counter() - t0)
    med = statistics.median
    return {"generator": generator, "size": side, "episodes": maps.num_maps, "max_steps": env.max_steps,
            "policy_ms_per_step": round(1e3 * med(step_s), 3),
            "shielded_ms_per_step": round(1e3 * med(shielded_s), 3),
            "all_rules_ms_per_step": round(1e3 * med(hybrid_s), 3),
            "policy_ms_per_episode": round(1e3 * med(step_s) * med(steps), 2),
            "prepare_ms_per_map": round(1e3 * med(prepare_s), 2),
            "policy_delivered": sum(delivered), "policy_steps_median": med(steps),
            "oracle_s_per_episode": round(med(oracle_s), 4), "oracle_s_max": round(max(oracle_s), 4),
            "oracle_delivered": sum(planned), "oracle_optimal": sum(optimal),
            "oracle_steps_median": med(oracle_steps) if oracle_steps else None,
            "compaction_s_per_episode": round(med(compaction_s), 4) if compaction_s else None}
