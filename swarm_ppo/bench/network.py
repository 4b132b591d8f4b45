"""`python -m swarm_ppo.bench network`: the network alone, forward+backward on real-shaped observations, eager
against torch.compile, in each precision and microbatch size, so that a compile lever is judged before it is
built into the trainer."""

from __future__ import annotations

import dataclasses
import time

import torch

from swarm_ppo.core.cli import compose_config
from swarm_ppo.core.config import obs_channels
from swarm_ppo.core.moves import move_set
from swarm_ppo.evaluation.timing import machine, median_rate
from swarm_ppo.learn.model import ActorCritic


def add_arguments(parser) -> None:
    parser.add_argument("--experiments", nargs="+", default=["exp1", "exp2"])
    parser.add_argument("--samples", type=int, default=1024, help="samples per timed call (one minibatch)")
    parser.add_argument("--microbatches", type=int, nargs="+", default=[64, 256, 1024])
    parser.add_argument("--repeats", type=int, default=5)


def bench(args) -> dict:
    from torch import _dynamo  # loaded only for this benchmark: it takes a while

    results = []
    for experiment in args.experiments:
        config = compose_config([f"experiment={experiment}"])
        size = tuple(config.data.size)
        channels = obs_channels(config.env)
        obs = (torch.rand(args.samples, channels, *size) < 0.1).to(torch.uint8)
        for precision in ("fp32", "bf16"):  # auto is one of them
            for micro in args.microbatches:
                for compiled in (False, True):
                    torch.manual_seed(0)
                    model = ActorCritic(config.model, channels, size, len(move_set(config.env.moves)),
                                        compute=dataclasses.replace(config.compute, precision=precision))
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
                    _dynamo.reset()
    return {"benchmark": "network", "machine": machine(), "samples": args.samples, "results": results}
