"""`python -m swarm_ppo.bench memory`: peak resident memory of real training runs (`python -m swarm_ppo.train`),
one process per speed variant."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

from swarm_ppo.bench import variants
from swarm_ppo.evaluation.timing import machine


def add_arguments(parser) -> None:
    parser.add_argument("--experiment", default="exp2")
    parser.add_argument("--variants", nargs="+", default=[variants.BASELINE, "compute.rollout_storage=state"],
                        help="one training process each: one argument of config overrides per variant")
    parser.add_argument("--episodes", type=int, default=100, help="ppo.total_episodes of each run")
    parser.add_argument("--device", default="cpu")


def bench(args) -> dict:
    results = []
    for variant in args.variants:
        with tempfile.TemporaryDirectory() as tmp:
            command = [sys.executable, "-m", "swarm_ppo.train", f"experiment={args.experiment}",
                       *variants.overrides(variant), f"ppo.total_episodes={args.episodes}", f"device={args.device}",
                       "logger.progress=false", f"hydra.run.dir={tmp}"]
            t0 = time.perf_counter()
            with subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) as proc:
                stderr = proc.stderr.read().decode()  # to EOF first, so a chatty child cannot fill the pipe
                _, status, usage = os.wait4(proc.pid, 0)  # the rusage of this child alone
                proc.returncode = os.waitstatus_to_exitcode(status)
            if proc.returncode != 0:
                last = (stderr.strip().splitlines() or ["no output"])[-1]
                raise ValueError(f"training for variant {variant!r} failed: {last}")
            config = variants.compose(args.experiment, variant, [])
            results.append({"experiment": args.experiment, "variant": variant, "episodes": args.episodes,
                            "num_envs": config.ppo.num_envs, "wall_s": round(time.perf_counter() - t0, 1),
                            "peak_rss_mib": round(usage.ru_maxrss / 1024, 1)})  # ru_maxrss is in KiB on Linux
    return {"benchmark": "memory", "machine": machine(), "device": args.device, "results": results}
