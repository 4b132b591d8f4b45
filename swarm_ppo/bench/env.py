"""`python -m swarm_ppo.bench env`: batched env-steps/s against the loop a user would otherwise write (one
NumPy environment per map, `reference.ReferenceSwarmEnv`), and A*/Dijkstra against scipy per map."""

from __future__ import annotations

import numpy as np
import torch

from swarm_ppo.core.cli import compose_config
from swarm_ppo.core.moves import move_set
from swarm_ppo.env.reference import ReferenceSwarmEnv
from swarm_ppo.env.swarm import SwarmEnv
from swarm_ppo.evaluation.timing import machine, median_rate, time_pathfinding
from swarm_ppo.maps import dataset

SETTINGS = {"10^3": "exp1", "20^3": "exp2"}  # the paper's exp1 and exp2 environments: their data and env groups


def add_arguments(parser) -> None:
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[64, 1024, 4096])
    parser.add_argument("--steps", type=int, default=100, help="env steps per timed call")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--maps", type=int, default=100, help="maps for the path-finding timing")
    parser.add_argument("--device", default="cpu")


def bench(args) -> dict:
    out: dict = {"benchmark": "env", "machine": machine(), "device": args.device, "results": []}
    for name, experiment in SETTINGS.items():
        config = compose_config([f"experiment={experiment}"])
        env_cfg = config.env
        maps = dataset.generate(config.data, env_cfg, seed=0, num_maps=256)
        for b in args.batch_sizes:
            env = SwarmEnv(env_cfg, maps, num_envs=b, device=args.device)
            env.reset()
            actions = torch.randint(0, env.num_actions, (args.steps, b), device=args.device)

            def run(env=env, actions=actions):
                for a in actions:
                    env.step(a)
                if args.device.startswith("cuda"):
                    torch.cuda.synchronize()

            rate = median_rate(run, args.steps * b, args.repeats)
            out["results"].append({"map": name, "num_envs": b, "env_steps_per_s": round(rate)})
        # The loop a user would otherwise write: one NumPy environment object per map, stepped in turn.
        moves = move_set(env_cfg.moves)
        refs = [ReferenceSwarmEnv(maps.obstacles[i], maps.paths[i, : maps.path_lengths[i]], moves, 10**9)
                for i in range(64)]
        for i, ref in enumerate(refs):
            ref.reset(maps.starts[i])
        ref_actions = np.random.default_rng(0).integers(0, len(moves), size=(20, len(refs)))

        def run_reference(refs=refs, ref_actions=ref_actions):
            for row in ref_actions:
                for ref, a in zip(refs, row, strict=True):
                    ref.step(int(a))

        ref_rate = median_rate(run_reference, ref_actions.size, args.repeats)
        best = max(r["env_steps_per_s"] for r in out["results"] if r["map"] == name)
        out["results"].append({"map": name, "reference_numpy_loop_env_steps_per_s": round(ref_rate),
                               "batched_best_over_reference": round(best / ref_rate, 1)})
    out["pathfinding"] = bench_pathfinding(args)
    return out


def bench_pathfinding(args) -> list[dict]:
    """Per-map time of our A*/Dijkstra and scipy's csgraph Dijkstra on the same maps (moore26)."""
    rows = []
    for name, experiment in SETTINGS.items():
        config = compose_config([f"experiment={experiment}"])
        maps = dataset.generate(config.data, config.env, seed=1, num_maps=args.maps)
        rows.append({"map": name, "maps": args.maps, "moves": "moore26",
                     **time_pathfinding(maps, move_set("moore26"), args.repeats)})
    return rows
