"""`python -m swarm_ppo.bench <benchmark> ...`: parse the command line, run one benchmark, print its JSON."""

from __future__ import annotations

import argparse
import json
import sys

import swarm_ppo.bench
from swarm_ppo.bench import decide, env, evaluation, flow, memory, network, planner, train, variants, viewer, vs_sb3
from swarm_ppo.core.atomic import atomic_write
from swarm_ppo.core.config import ConfigError

BENCHMARKS = {  # name: (module, help)
    "env": (env, "batched env steps/s vs a per-environment NumPy loop; A*/Dijkstra vs scipy"),
    "train": (train, "end-to-end PPO env-steps/s per variant, network samples/s, FLOPs vs peak"),
    "network": (network, "the network alone: eager vs torch.compile, fp32/bf16, microbatches"),
    "memory": (memory, "peak RSS of real training runs, one process per variant"),
    "eval": (evaluation, "batched evaluation episodes/s of a trained checkpoint"),
    "planner": (planner, "A*/Dijkstra per scenario on a large voxel map, beside scipy's Dijkstra"),
    "decide": (decide, "an ego policy's time per step and the oracle's per episode, as the map grows"),
    "flow": (flow, "the flow field's Darcy solve and drift tables per map as the map grows, beside scipy"),
    "viewer": (viewer, "one episode's viewer file: its size and its load time in a headless Chromium"),
    "vs-sb3": (vs_sb3, "our trainer vs Stable-Baselines3 PPO, same env, network and settings"),
}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m swarm_ppo.bench", description=swarm_ppo.bench.__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="which", required=True)
    for name, (module, help_text) in BENCHMARKS.items():
        command = sub.add_parser(name, help=help_text)
        module.add_arguments(command)
        command.add_argument("--out", help="also write the JSON here")
    args = parser.parse_args(argv)
    numbers = [*getattr(args, "batch_sizes", []), *(getattr(args, k, 1) for k in
               ("steps", "iterations", "repeats", "episodes", "num_envs", "threads", "samples")),
               *getattr(args, "microbatches", [])]
    if min(numbers) < 1:
        parser.error("--batch-sizes, --steps, --iterations, --repeats, --episodes, --num-envs, --threads, "
                     "--samples and --microbatches must be >= 1")
    for variant in getattr(args, "variants", []):
        try:
            variants.check(variant)
        except (ConfigError, ValueError) as exc:  # ValueError: unbalanced quotes
            parser.error(f"variant {variant!r}: {exc}")
    try:
        result = BENCHMARKS[args.which][0].bench(args)
    except (ValueError, OSError) as exc:  # a bad checkpoint or config value: one line, no traceback
        parser.exit(2, f"python -m swarm_ppo.bench {args.which}: error: {exc}\n")
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        with atomic_write(args.out) as fh:
            fh.write(text.encode())


if __name__ == "__main__":
    main(sys.argv[1:])
