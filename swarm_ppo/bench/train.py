"""`python -m swarm_ppo.bench train`: end-to-end PPO env-steps/s per speed variant in exp1 and exp2 settings,
the network's samples/s, FLOPs against the measured matmul peak, and with --profile each part's own time."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import torch

from swarm_ppo.bench import variants
from swarm_ppo.core.sections import exclusive
from swarm_ppo.evaluation.timing import machine, median_rate
from swarm_ppo.learn import precision
from swarm_ppo.learn.train import Trainer


def add_arguments(parser) -> None:
    parser.add_argument("--experiments", nargs="+", default=["exp1", "exp2"])
    parser.add_argument("--iterations", type=int, default=3, help="timed PPO iterations per experiment and variant")
    parser.add_argument("--variants", nargs="+",
                        default=[variants.BASELINE, "compute.precision=bf16", "compute.channels_last=true",
                                 "compute.precision=bf16 compute.channels_last=true"],
                        help="timed side by side: each one argument of config overrides (quote several), e.g. "
                             f"{variants.BASELINE}, compute=fast, 'compute.precision=bf16 compute.microbatch_size=256'")
    parser.add_argument("--profile", action="store_true",
                        help="add each part's own time per iteration (env step, render, forward, GAE, ...)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--device", default="cpu")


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


def bench(args) -> dict:
    """End-to-end PPO iterations in exp1 and exp2 settings for each variant, interleaved iteration by
    iteration so that machine noise falls on all alike; the network alone; FLOPs against the matmul peak."""
    peaks = {}  # GFLOP/s per precision, measured only for those some variant computes in: emulated bf16 (an
    # AVX2 CPU) multiplies at 0.3 GFLOP/s, so its probe alone would take minutes

    def peak_of(computed_in: str) -> float:
        if computed_in not in peaks:
            dtype = torch.bfloat16 if computed_in == "bf16" else torch.float32
            peaks[computed_in] = round(matmul_peak_gflops(dtype, args.device), 1)
        return peaks[computed_in]

    rows = [row for experiment in args.experiments for row in _time_training(experiment, args, peak_of)]
    return {"benchmark": "train", "machine": machine(), "device": args.device, "matmul_peak_gflops": peaks,
            "results": rows}


def _time_training(experiment: str, args, peak_of) -> list[dict]:
    extra = [f"device={args.device}", "data.num_maps=256", "logger.progress=false", "logger.tensorboard=false"]
    with tempfile.TemporaryDirectory() as tmp:
        trainers = {}
        for i, variant in enumerate(args.variants):
            config = variants.compose(experiment, variant, extra)
            trainers[variant] = trainer = Trainer(config, Path(tmp, str(i)))
            # Always on: ~300 sections per iteration cost well under a millisecond of a >= 1 s iteration.
            # Only --profile waits for a GPU at each section's end; without it the CUDA split is approximate.
            trainer.sections.enabled = True
            trainer.sections.sync = trainer.sections.sync and args.profile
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
            rows.append(_training_row(experiment, variant, trainer, seconds[variant], splits[variant], peak_of, args))
    return rows


def _training_row(experiment, variant, trainer, seconds, splits, peak_of, args) -> dict:
    config, p = trainer.config, trainer.config.ppo
    steps = p.num_envs * p.rollout_steps
    model = trainer.model
    # a real minibatch: a random quarter of the rollout, as the update draws it (the maps of many episodes)
    picked = torch.randperm(steps, generator=torch.Generator().manual_seed(0))[:steps // p.minibatches]
    obs = trainer.rollout.observations(picked.to(trainer.device), trainer.env)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-9)

    def forward_backward():  # in the variant's microbatches, as its update runs them
        for piece in obs.split(config.compute.microbatch_size or len(obs)):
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
    computed_in = precision.resolved(config.compute.precision, trainer.device.type)  # auto: fp32 or bf16 here
    peak = peak_of(computed_in)
    row = {
        "experiment": experiment, "variant": variant, "overrides": variants.overrides(variant),
        "precision": computed_in,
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
