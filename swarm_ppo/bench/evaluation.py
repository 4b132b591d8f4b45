"""`python -m swarm_ppo.bench eval`: full evaluation episodes per second of a trained checkpoint, batched over
held-out maps, per speed variant."""

from __future__ import annotations

import dataclasses

import torch

from swarm_ppo.bench import variants
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.evaluation import evaluate
from swarm_ppo.evaluation.factory import make_controller
from swarm_ppo.evaluation.timing import machine, median_rate


def add_arguments(parser) -> None:
    parser.add_argument("--checkpoint", required=True, help="run directory or checkpoint file")
    parser.add_argument("--experiment", default="exp1")
    parser.add_argument("--variants", nargs="+", default=[variants.BASELINE, "compute.precision=bf16"],
                        help="one argument of config overrides per variant")
    parser.add_argument("--episodes", type=int, default=4096, help="held-out maps, one episode each")
    parser.add_argument("--num-envs", type=int, default=4096, help="maps stepped in parallel")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--device", default="cpu")


def bench(args) -> dict:
    extra = [f"device={args.device}", f"eval.checkpoint={args.checkpoint}", f"eval.num_maps={args.episodes}"]
    base = variants.compose(args.experiment, variants.BASELINE, extra)
    count = base.env.num_particles
    maps = evaluate.with_start_sets(evaluate.held_out_maps(base, [count]), base.env, count,
                                    base.eval.data_seed)
    env_cfg = dataclasses.replace(base.env, starts="dataset")
    results = []
    for variant in args.variants:
        config = variants.compose(args.experiment, variant, extra)
        torch.manual_seed(config.seed)
        controller = make_controller(config)
        env = SwarmEnv(env_cfg, maps, min(args.num_envs, maps.num_maps), args.device, seed=config.seed)
        records = {}

        def run(env=env, controller=controller, records=records):
            records.update(evaluate.run_episodes(env, controller, maps.num_maps))

        rate = median_rate(run, maps.num_maps, args.repeats)
        # four significant digits, not an integer: a slow run must not read as 0 episodes/s
        results.append({"experiment": args.experiment, "variant": variant, "episodes": maps.num_maps,
                        "num_envs": env.num_envs, "episodes_per_s": float(f"{rate:.4g}"),
                        "mean_episode_steps": round(float(records["steps"].mean()), 2),
                        "reached_all_rate": round(float(records["reached_all"].mean()), 4)})
    return {"benchmark": "eval", "machine": machine(), "device": args.device, "checkpoint": args.checkpoint,
            "greedy": False, "results": results}
