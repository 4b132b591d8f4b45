"""Benchmarks that print JSON: `python -m swarm_ppo.bench env|train|network|memory|eval|vs-sb3|planner`.

What each measures, and the figures on the project machine: docs/performance.md.

Every figure is a median over repeats, and every comparison is measured side by side in one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

from swarm_ppo import dataset
from swarm_ppo.config import DataConfig, EnvConfig, obs_channels
from swarm_ppo.env import SwarmEnv
from swarm_ppo.model import ActorCritic
from swarm_ppo.moves import move_set
from swarm_ppo.pathfinding import shortest_path, walkable_mask
from swarm_ppo.reference import ReferenceSwarmEnv, grid_graph

SETTINGS = {  # the paper's exp1 and exp2 environments
    "10^3": (DataConfig(size=[10, 10, 10], max_obstacles=8, max_obstacle_size=3), EnvConfig(num_particles=2)),
    "20^3": (DataConfig(size=[20, 20, 20], max_obstacles=15, max_obstacle_size=4), EnvConfig(num_particles=3)),
}


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "torch": torch.__version__, "torch_threads": torch.get_num_threads(),
            "date": time.strftime("%Y-%m-%d")}


def median_rate(fn, work: float, repeats: int) -> float:
    """Median over `repeats` of work / seconds of one call of `fn` (after one warm-up call)."""
    fn()
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        rates.append(work / (time.perf_counter() - t0))
    return statistics.median(rates)


def bench_env(args) -> dict:
    out: dict = {"benchmark": "env", "machine": machine(), "device": args.device, "results": []}
    for name, (data, env_cfg) in SETTINGS.items():
        maps = dataset.generate(data, env_cfg, seed=0, num_maps=256)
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
    return [_time_pathfinding(name, data, env_cfg, args) for name, (data, env_cfg) in SETTINGS.items()]


def _time_pathfinding(name: str, data: DataConfig, env_cfg: EnvConfig, args) -> dict:
    maps = dataset.generate(data, env_cfg, seed=1, num_maps=args.maps)
    return {"map": name, "maps": args.maps, "moves": "moore26",
            **time_pathfinding(maps, move_set("moore26"), args.repeats)}


def time_pathfinding(maps: dataset.MapSet, moves: np.ndarray, repeats: int) -> dict:
    """Milliseconds per map, (0,0,0) -> t for one particle: our A* and Dijkstra, scipy's Dijkstra."""
    from scipy.sparse.csgraph import dijkstra

    walk = walkable_mask(maps.obstacles, (1, 1, 1))
    goal = tuple(s - 1 for s in maps.size)
    result = {}
    for algo in ("astar", "dijkstra"):
        def run(algo=algo):
            for w in walk:
                shortest_path(w, moves, (0, 0, 0), goal, algo)
        result[f"{algo}_ms_per_map"] = round(1e3 / median_rate(run, len(walk), repeats), 4)
    # scipy needs a sparse graph: building it is timed separately from its Dijkstra.
    graphs = [grid_graph(w, moves) for w in walk]
    goal_id = int(np.ravel_multi_index(goal, maps.size))

    def run_scipy():
        for g in graphs:
            dijkstra(g, indices=0, min_only=True)[goal_id]

    result["scipy_dijkstra_ms_per_map"] = round(1e3 / median_rate(run_scipy, len(graphs), repeats), 4)
    result["scipy_graph_build_ms_per_map"] = round(
        1e3 / median_rate(lambda: [grid_graph(w, moves) for w in walk[:10]], 10, 1), 4)
    return result


# Speed levers by name (docs/performance.md); a variant joins them with "+", and "fp32" is none of them.
LEVERS = {"bf16": "model.precision=bf16", "channels_last": "model.channels_last=true",
          "state": "ppo.rollout_storage=state"}
SIZED_LEVERS = {"micro": "ppo.microbatch_size", "chunk": "model.inference_chunk"}  # micro256: 256 samples


def _lever_override(name: str) -> str | None:
    if name in LEVERS:
        return LEVERS[name]
    for prefix, key in SIZED_LEVERS.items():
        size = name.removeprefix(prefix)
        if size != name and size.isdigit():
            return f"{key}={size}"
    return None


def variant_overrides(variant: str) -> list[str]:
    if variant == "fp32":
        return []
    overrides = [_lever_override(name) for name in variant.split("+")]
    if None in overrides:
        unknown = variant.split("+")[overrides.index(None)]
        raise ValueError(f"variant {variant!r}: unknown lever {unknown!r}; levers are {', '.join(LEVERS)}, "
                         f"{', '.join(p + '<N>' for p in SIZED_LEVERS)}, joined with '+', or fp32 for none")
    return overrides


def compose_config(experiment: str, variant: str, extra: list[str]):
    from hydra import compose, initialize_config_dir

    from swarm_ppo.cli import CONFIG_DIR
    from swarm_ppo.config import validate

    with initialize_config_dir(CONFIG_DIR, version_base="1.3"):
        return validate(compose("config", overrides=[f"experiment={experiment}", *variant_overrides(variant),
                                                     *extra]))


def matmul_peak_gflops(dtype: torch.dtype, device: str, n: int = 2048, repeats: int = 5) -> float:
    """The device's measured matrix-multiply rate: an n x n product, median of `repeats`."""
    a, b = (torch.randn(n, n, device=device).to(dtype) for _ in range(2))

    def product():
        a @ b
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    return 2 * n**3 / 1e9 * median_rate(product, 1, repeats)


def training_flops(model: torch.nn.Module, obs: torch.Tensor, epochs: int, rollout_steps: int) -> dict:
    """FLOPs per sample of the network's forward and forward+backward (counted by PyTorch's
    FlopCounterMode: convolutions and matrix products), and per trained env-step: one rollout forward,
    the last-value forward shared by `rollout_steps` steps, and `epochs` forward+backward passes.
    (Bootstrap values of truncated episodes, a forward for a few per cent of steps, are left out.)"""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter, torch.no_grad():
        model(obs)
    forward = counter.get_total_flops() / len(obs)
    with FlopCounterMode(display=False) as counter:
        logits, value = model(obs)
        (logits.sum() + value.sum()).backward()
    model.zero_grad(set_to_none=True)
    forward_backward = counter.get_total_flops() / len(obs)
    return {"forward_flops_per_sample": round(forward), "forward_backward_flops_per_sample": round(forward_backward),
            "train_flops_per_env_step": round(forward * (1 + 1 / rollout_steps) + epochs * forward_backward)}


def bench_train(args) -> dict:
    """End-to-end PPO iterations in exp1 and exp2 settings for each variant, interleaved iteration by
    iteration so that machine noise falls on all alike; the network alone; FLOPs against the matmul peak."""
    peaks = {"fp32": round(matmul_peak_gflops(torch.float32, args.device), 1),
             "bf16": round(matmul_peak_gflops(torch.bfloat16, args.device), 1)}
    return {"benchmark": "train", "machine": machine(), "device": args.device, "matmul_peak_gflops": peaks,
            "results": [row for experiment in args.experiments for row in _time_training(experiment, args, peaks)]}


def _time_training(experiment: str, args, peaks: dict) -> list[dict]:
    import tempfile

    from swarm_ppo.train import Trainer

    extra = [f"device={args.device}", "data.num_maps=256", "logger.progress=false", "logger.tensorboard=false"]
    with tempfile.TemporaryDirectory() as tmp:
        trainers = {}
        for variant in args.variants:
            trainers[variant] = trainer = Trainer(compose_config(experiment, variant, extra), Path(tmp, variant))
            # Always on: ~300 sections per iteration cost well under a millisecond of a >= 1 s iteration.
            # Only --profile waits for a GPU at each section's end; without it the CUDA split is approximate.
            trainer.sections.enabled = True
            trainer.sections.sync = trainer.sections.sync and args.profile
            # rendering happens inside env.step (and, with state storage, per minibatch): time it where it is
            trainer.env.observe = trainer.sections.wrap("render", trainer.env.observe)
        seconds = {v: [] for v in trainers}
        splits = {v: [] for v in trainers}
        with open(Path(tmp, "metrics.jsonl"), "w") as metrics_file:
            for i in range(args.iterations + 1):  # the first iteration of each is a warm-up
                for variant, trainer in trainers.items():
                    trainer.sections.reset()
                    t0 = time.perf_counter()
                    trainer.iterate(None, metrics_file)
                    if i:
                        seconds[variant].append(time.perf_counter() - t0)
                        splits[variant].append(trainer.sections.reset())
        rows = []
        for variant, trainer in trainers.items():
            trainer.sections.enabled = False
            rows.append(_training_row(experiment, variant, trainer, seconds[variant], splits[variant], peaks, args))
    return rows


def _training_row(experiment, variant, trainer, seconds, splits, peaks, args) -> dict:
    from swarm_ppo.sections import exclusive

    config, p = trainer.config, trainer.config.ppo
    steps = p.num_envs * p.rollout_steps
    model = trainer.model
    obs = trainer.rollout.observations(torch.arange(steps // p.minibatches), trainer.env)  # a real minibatch
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-9)

    def forward_backward():  # in the variant's microbatches, as its update runs them
        for piece in obs.split(p.microbatch_size or len(obs)):
            logits, value = model(piece)
            (logits.square().mean() + value.mean()).backward()
        optimizer.step()
        optimizer.zero_grad()

    net_rate = median_rate(forward_backward, len(obs), args.repeats)
    flops = training_flops(model, obs, p.epochs, p.rollout_steps)
    med = statistics.median
    rate = steps / med(seconds)
    update_s = med(s["update"] for s in splits)
    achieved = flops["train_flops_per_env_step"] * rate / 1e9
    peak = peaks[config.model.precision]
    row = {
        "experiment": experiment, "variant": variant, "overrides": variant_overrides(variant),
        "num_envs": p.num_envs, "rollout_steps": p.rollout_steps, "epochs": p.epochs, "minibatches": p.minibatches,
        "iterations_timed": args.iterations, "train_env_steps_per_s": round(rate),
        "network_fwd_bwd_samples_per_s": round(net_rate),
        "rollout_s_per_iteration": round(med(s["rollout"] for s in splits), 4),
        "update_s_per_iteration": round(update_s, 4),
        # the update runs epochs x batch samples forward and backward: the share the network alone explains
        "network_share_of_update": round(p.epochs * steps / net_rate / update_s, 3),
        **flops, "achieved_gflops": round(achieved, 2), "matmul_peak_gflops": peak,
        "share_of_matmul_peak": round(achieved / peak, 4),
    }
    if args.profile:  # each section's own time (less the sections inside it), median over iterations
        own = [exclusive(s) for s in splits]
        names = sorted(set().union(*own))
        row["profile_own_s_per_iteration"] = {n: round(med(o.get(n, 0.0) for o in own), 5) for n in names}
        own_median = row["profile_own_s_per_iteration"]
        row["profile_own_share"] = {n: round(v / med(seconds), 4) for n, v in own_median.items()}
        row["profile_unaccounted_share"] = round(1 - sum(row["profile_own_share"].values()), 4)
    return row


def bench_network(args) -> dict:
    """The network alone, forward+backward on real-shaped observations: eager against torch.compile, in
    each precision and microbatch size, so a compile lever is judged before it is built into the trainer."""
    import torch._dynamo

    results = []
    for experiment in args.experiments:
        config = compose_config(experiment, "fp32", [])
        size = tuple(config.data.size)
        channels = obs_channels(config.env)
        obs = (torch.rand(args.samples, channels, *size) < 0.1).to(torch.uint8)
        for precision in ("fp32", "bf16"):
            for micro in args.microbatches:
                for compiled in (False, True):
                    torch.manual_seed(0)
                    model = ActorCritic(dataclasses.replace(config.model, precision=precision), channels, size,
                                        len(move_set(config.env.moves)))
                    forward = torch.compile(model, dynamic=False) if compiled else model
                    optimizer = torch.optim.Adam(model.parameters(), lr=1e-9)

                    def step(forward=forward, optimizer=optimizer, micro=micro, obs=obs):
                        for piece in obs.split(micro):
                            logits, value = forward(piece)
                            (logits.square().mean() + value.mean()).backward()
                        optimizer.step()
                        optimizer.zero_grad()

                    t0 = time.perf_counter()
                    step()  # the first call compiles
                    first = time.perf_counter() - t0
                    results.append({"experiment": experiment, "precision": precision, "microbatch": micro,
                                    "compiled": compiled, "first_call_s": round(first, 2),
                                    "fwd_bwd_samples_per_s": round(median_rate(step, args.samples, args.repeats))})
                    torch._dynamo.reset()
    return {"benchmark": "network", "machine": machine(), "samples": args.samples, "results": results}


def bench_memory(args) -> dict:
    """Peak resident memory of real training runs (`python -m swarm_ppo.train`), one process per variant."""
    import subprocess
    import tempfile

    results = []
    for variant in args.variants:
        with tempfile.TemporaryDirectory() as tmp:
            command = [sys.executable, "-m", "swarm_ppo.train", f"experiment={args.experiment}",
                       *variant_overrides(variant), f"ppo.total_episodes={args.episodes}", f"device={args.device}",
                       "logger.progress=false", f"hydra.run.dir={tmp}"]
            t0 = time.perf_counter()
            with subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) as proc:
                stderr = proc.stderr.read().decode()  # to EOF first, so a chatty child cannot fill the pipe
                _, status, usage = os.wait4(proc.pid, 0)  # the rusage of this child alone
                proc.returncode = os.waitstatus_to_exitcode(status)
            if proc.returncode != 0:
                last = (stderr.strip().splitlines() or ["no output"])[-1]
                raise ValueError(f"training for variant {variant!r} failed: {last}")
            config = compose_config(args.experiment, variant, [])
            results.append({"experiment": args.experiment, "variant": variant, "episodes": args.episodes,
                            "num_envs": config.ppo.num_envs, "wall_s": round(time.perf_counter() - t0, 1),
                            "peak_rss_mib": round(usage.ru_maxrss / 1024, 1)})  # ru_maxrss is in KiB on Linux
    return {"benchmark": "memory", "machine": machine(), "device": args.device, "results": results}


def bench_eval(args) -> dict:
    """Full evaluation episodes per second of a trained checkpoint, batched over held-out maps."""
    from swarm_ppo import evaluate

    extra = [f"device={args.device}", f"eval.checkpoint={args.checkpoint}", f"eval.num_maps={args.episodes}"]
    base = compose_config(args.experiment, "fp32", extra)
    count = base.env.num_particles
    maps = evaluate.with_start_sets(evaluate.held_out_maps(base, [count]), base.env.start_box, count,
                                    base.eval.data_seed)
    env_cfg = dataclasses.replace(base.env, starts="dataset")
    results = []
    for variant in args.variants:
        config = compose_config(args.experiment, variant, extra)
        torch.manual_seed(config.seed)
        controller = evaluate.make_controller(config, torch.device(args.device))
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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m swarm_ppo.bench", description=__doc__)
    sub = parser.add_subparsers(dest="which", required=True)
    env = sub.add_parser("env", help="batched env steps/s vs a per-environment NumPy loop; A*/Dijkstra vs scipy")
    env.add_argument("--batch-sizes", type=int, nargs="+", default=[64, 1024, 4096])
    env.add_argument("--steps", type=int, default=100, help="env steps per timed call")
    env.add_argument("--repeats", type=int, default=5)
    env.add_argument("--maps", type=int, default=100, help="maps for the path-finding timing")
    env.add_argument("--device", default="cpu")
    env.add_argument("--out", help="also write the JSON here")
    train = sub.add_parser("train", help="end-to-end PPO env-steps/s per variant, network samples/s, FLOPs vs peak")
    train.add_argument("--experiments", nargs="+", default=["exp1", "exp2"])
    train.add_argument("--iterations", type=int, default=3, help="timed PPO iterations per experiment and variant")
    train.add_argument("--variants", nargs="+", default=["fp32", "bf16", "channels_last", "bf16+channels_last"],
                       help=f"timed side by side: fp32 (no lever) or levers joined by '+' from {', '.join(LEVERS)}")
    train.add_argument("--profile", action="store_true",
                       help="add each part's own time per iteration (env step, render, forward, GAE, ...)")
    network = sub.add_parser("network", help="the network alone: eager vs torch.compile, fp32/bf16, microbatches")
    network.add_argument("--experiments", nargs="+", default=["exp1", "exp2"])
    network.add_argument("--samples", type=int, default=1024, help="samples per timed call (one minibatch)")
    network.add_argument("--microbatches", type=int, nargs="+", default=[64, 256, 1024])
    memory = sub.add_parser("memory", help="peak RSS of real training runs, one process per variant")
    memory.add_argument("--experiment", default="exp2")
    memory.add_argument("--variants", nargs="+", default=["fp32", "state"])
    memory.add_argument("--episodes", type=int, default=100, help="ppo.total_episodes of each run")
    evaluation = sub.add_parser("eval", help="batched evaluation episodes/s of a trained checkpoint")
    evaluation.add_argument("--checkpoint", required=True, help="run directory or checkpoint file")
    evaluation.add_argument("--experiment", default="exp1")
    evaluation.add_argument("--variants", nargs="+", default=["fp32", "bf16"])
    evaluation.add_argument("--episodes", type=int, default=4096, help="held-out maps, one episode each")
    evaluation.add_argument("--num-envs", type=int, default=4096, help="maps stepped in parallel")
    planner = sub.add_parser("planner", help="A*/Dijkstra per scenario on a large voxel map, beside scipy's Dijkstra")
    from swarm_ppo import scenarios

    scenarios.add_bench_arguments(planner)
    sb3 = sub.add_parser("vs-sb3", help="our trainer vs Stable-Baselines3 PPO, same env, network and settings")
    from swarm_ppo import sb3_bench  # imports this module's helpers, so it loads after them

    sb3_bench.add_arguments(sb3)
    for command in (train, evaluation, network):
        command.add_argument("--repeats", type=int, default=5)
    for command in (train, memory, evaluation):
        command.add_argument("--device", default="cpu")
    for command in (train, memory, evaluation, sb3, network, planner):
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
            variant_overrides(variant)
        except ValueError as exc:
            parser.error(str(exc))
    run = {"env": bench_env, "train": bench_train, "network": bench_network, "memory": bench_memory, "eval": bench_eval,
           "vs-sb3": sb3_bench.bench_vs_sb3, "planner": scenarios.bench_planner}[args.which]
    try:
        result = run(args)
    except (ValueError, OSError) as exc:  # a bad checkpoint or config value: one line, no traceback
        parser.exit(2, f"python -m swarm_ppo.bench {args.which}: error: {exc}\n")
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        from swarm_ppo.atomic import atomic_write

        with atomic_write(args.out) as fh:
            fh.write(text.encode())


if __name__ == "__main__":
    main(sys.argv[1:])
